"""Offscreen rendering of a :class:`~posenet.render.scene.SceneDescription` with pyrender.

Two passes per image:

- a **label pass** with ``RenderFlags.SEG``: multisampling is off, so each pixel holds exactly one
  surface, sampled at the pixel centre. Its colours encode the instance ids and its depth is the
  label depth from which object coordinates are computed;
- a **lit pass** (antialiased by pyrender's 4x multisampling) for the RGB image, composited over
  the background with the coverage alpha.

Amodal masks (the full silhouette of each labelled object, as if it were alone) come from further
label passes, one per object, drawn only into the object's projected bounding box: a viewport of
that size keeps each pass to a few milliseconds, and the rasteriser is the one that drew the
visible mask, so the visible mask is always a subset of the amodal mask.

Convention:
    OpenCV camera at the boundary: ``K`` is OpenCV's, the centre of pixel column ``u`` is at
    ``x = u``. pyrender's IntrinsicsCamera puts it at ``u + 0.5``, so it is given ``cx + 0.5`` and
    ``cy + 0.5``; its OpenGL camera looks down -z with y up, so its pose in the (OpenCV) world is
    a rotation by pi about x.

Only one pyrender OffscreenRenderer can live in a process (a second one fails with an EGL error),
so use :func:`shared_renderer`, which creates it lazily in the calling process and reuses it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import pyrender  # noqa: E402
from OpenGL import GL  # noqa: E402
from pyrender.constants import GLTF, RenderFlags  # noqa: E402
from pyrender.renderer import Renderer  # noqa: E402
from pyrender.shader_program import ShaderProgramCache  # noqa: E402

from posenet.render.scene import PlacedObject, SceneDescription, SurfaceMaterial, TablePlane  # noqa: E402

__all__ = ["LabelRender", "SceneRenderer", "shared_renderer"]

_SHADER_DIR = Path(__file__).resolve().parent / "shaders"
_OPENGL_FROM_OPENCV = np.diag([1.0, -1.0, -1.0, 1.0])
_MESH_CACHE_SIZE = 1024
_TABLE_GRID = 16


@dataclass
class LabelRender:
    """Output of the label passes.

    Attributes:
        instance_map: (H, W) uint8, the instance id of the surface at each pixel; 0 where the
            surface is the table, a distractor or nothing.
        depth: (H, W) float32, z of the surface at each pixel centre, metres; 0 where nothing is
            drawn.
        amodal: (N, H, W) bool, the silhouette of each labelled object alone, in instance-id order.
    """

    instance_map: np.ndarray
    depth: np.ndarray
    amodal: np.ndarray


class _Readback(Renderer):
    """pyrender's renderer with a leaner framebuffer read-back.

    pyrender always reads and linearises depth, with boolean-index numpy passes; posenet's lit
    pass needs no depth, and its label pass needs depth converted in a few whole-array
    operations. Together this saves about a tenth of a frame's time on llvmpipe. Only
    ``_read_main_framebuffer`` differs; the framebuffers are pyrender's own.
    """

    def _read_main_framebuffer(self, scene, flags):
        width, height = self._main_fb_dims
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self._main_fb_ms)
        GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, self._main_fb)
        GL.glBlitFramebuffer(0, 0, width, height, 0, 0, width, height, GL.GL_COLOR_BUFFER_BIT, GL.GL_LINEAR)
        label_pass = bool(flags & RenderFlags.SEG)
        if label_pass:
            GL.glBlitFramebuffer(0, 0, width, height, 0, 0, width, height, GL.GL_DEPTH_BUFFER_BIT, GL.GL_NEAREST)
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self._main_fb)
        channels, fmt = (4, GL.GL_RGBA) if flags & RenderFlags.RGBA else (3, GL.GL_RGB)
        color = np.frombuffer(GL.glReadPixels(0, 0, width, height, fmt, GL.GL_UNSIGNED_BYTE), dtype=np.uint8)
        color = color.reshape(height, width, channels)[::-1]
        if not label_pass:
            return color, None
        window = np.frombuffer(GL.glReadPixels(0, 0, width, height, GL.GL_DEPTH_COMPONENT, GL.GL_FLOAT),
                               dtype=np.float32).reshape(height, width)[::-1]
        camera = scene.main_camera_node.camera
        near, far = np.float32(camera.znear), np.float32(camera.zfar)
        # Window depth d in [0, 1] to eye depth z (perspective projection); d = 1 is the clear value.
        ndc = window * np.float32(2.0) - np.float32(1.0)
        depth = (np.float32(2.0) * near * far) / ((far + near) - ndc * (far - near))
        depth[window == 1.0] = 0.0
        return color, depth


@dataclass
class _BuiltScene:
    scene: pyrender.Scene
    labelled: dict  # instance id -> node
    distractors: list
    table: list  # the table's node, if any
    camera: pyrender.IntrinsicsCamera


@dataclass
class _MeshBuffers:
    positions: np.ndarray  # (V, 3) float32, object frame
    normals: np.ndarray  # (V, 3) float32
    faces: np.ndarray  # (F, 3) uint32


def _mesh_buffers(model_mesh, crease_aware: bool = True) -> _MeshBuffers:
    if crease_aware:
        # Smooth on curved parts, sharp on box edges. Splitting vertices moves no position, so
        # the label geometry is unchanged. trimesh takes ~10 ms per mesh for this: done once per
        # model and cached.
        shaded = model_mesh.smooth_shaded
        positions = np.asarray(shaded.vertices, dtype=np.float32)
        normals = np.asarray(shaded.vertex_normals, dtype=np.float32)
        faces = np.asarray(shaded.faces, dtype=np.uint32)
    else:
        positions = np.asarray(model_mesh.vertices, dtype=np.float32)
        normals = np.asarray(model_mesh.vertex_normals, dtype=np.float32)
        faces = np.asarray(model_mesh.faces, dtype=np.uint32)
    if not model_mesh.is_volume:
        # Open or inconsistently wound meshes are seen from both sides. pyrender always culls
        # back faces in its label pass, so both sides are drawn as explicit triangles with their
        # own outward normals, and both passes see the same surfaces.
        offset = np.uint32(len(positions))
        positions = np.concatenate([positions, positions])
        normals = np.concatenate([normals, -normals])
        faces = np.concatenate([faces, faces[:, ::-1] + offset])
    return _MeshBuffers(positions, normals, faces)


def _pyrender_material(material: SurfaceMaterial) -> pyrender.MetallicRoughnessMaterial:
    texture = None
    if material.texture is not None:
        texture = pyrender.Texture(
            source=np.ascontiguousarray(material.texture),
            source_channels="RGB",
            # Bilinear within the nearest mipmap level: trilinear filtering costs llvmpipe a
            # tenth more on a full-screen textured table, for no visible gain at this scale.
            sampler=pyrender.Sampler(
                magFilter=GLTF.LINEAR,
                minFilter=GLTF.LINEAR_MIPMAP_NEAREST,
                wrapS=GLTF.REPEAT,
                wrapT=GLTF.REPEAT,
            ),
        )
    return pyrender.MetallicRoughnessMaterial(
        baseColorFactor=[*map(float, material.base_color), 1.0],
        metallicFactor=float(material.metallic),
        roughnessFactor=float(material.roughness),
        baseColorTexture=texture,
        doubleSided=False,
    )


def _texcoords(positions: np.ndarray, material: SurfaceMaterial) -> np.ndarray | None:
    if material.texture is None:
        return None
    return (positions.astype(np.float64) @ np.asarray(material.texture_axes).T).astype(np.float32)


def _light_pose(position: np.ndarray, direction: np.ndarray) -> np.ndarray:
    # pyrender lights shine along the -z axis of their node.
    z = -np.asarray(direction, dtype=np.float64)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, y, z, position
    return pose


def _projected_box(obj: PlacedObject, K: np.ndarray, size: tuple[int, int]) -> tuple[tuple[int, int, int, int] | None, float]:
    """Pixel range (x0, y0, x1, y1), inclusive, of the pixel centres the object can cover (None
    when it projects outside the image), and the largest depth of its vertices."""
    H, W = size
    points = np.asarray(obj.model.mesh.vertices, dtype=np.float64) @ obj.R.T + obj.t
    z = points[:, 2]
    if np.any(z <= 1e-6):
        return (0, 0, W - 1, H - 1), float(z.max())
    uv = (points[:, :2] / z[:, None]) @ K[:2, :2].T + K[:2, 2]
    lo = np.floor(uv.min(axis=0)).astype(int)
    hi = np.ceil(uv.max(axis=0)).astype(int)
    x0, y0 = max(lo[0], 0), max(lo[1], 0)
    x1, y1 = min(hi[0], W - 1), min(hi[1], H - 1)
    if x0 > x1 or y0 > y1:
        return None, float(z.max())
    return (x0, y0, x1, y1), float(z.max())


class SceneRenderer:
    """Renders scene descriptions into label maps and RGB images.

    The pyrender OffscreenRenderer is created on first use in the calling process (so a renderer
    built before a fork or a spawn is harmless) and resized as images of other sizes come in.
    Mesh buffers are cached per object model. A scene description is treated as immutable once
    drawn: its passes reuse the uploaded pyrender scene.

    Args:
        znear: near clipping distance, metres. The depth buffer's resolution at distance ``z``
            is about ``z**2 / znear * 6e-8`` m (24-bit), 1.2 micrometres at 1 m for 0.05.
        zfar: far clipping distance, metres.
    """

    def __init__(self, znear: float = 0.05, zfar: float = 20.0) -> None:
        if not 0 < znear < zfar:
            raise ValueError(f"znear, zfar: expected 0 < znear < zfar, got {znear}, {zfar}")
        self.znear = float(znear)
        self.zfar = float(zfar)
        self._offscreen: pyrender.OffscreenRenderer | None = None
        self._buffers: dict[int, tuple[object, _MeshBuffers]] = {}
        # The pyrender scene of the last description drawn, so that its passes share the upload.
        self._built_for: SceneDescription | None = None
        self._built: _BuiltScene | None = None

    # ------------------------------------------------------------------ set-up
    def _viewport(self, width: int, height: int) -> pyrender.OffscreenRenderer:
        if self._offscreen is None:
            self._offscreen = pyrender.OffscreenRenderer(width, height)
            # pyrender exposes no hooks: its renderer becomes the read-back subclass above (no
            # state of its own), and it compiles posenet's shaders, which read pyrender's
            # uniforms (shaders/mesh.vert says why they differ).
            self._offscreen._renderer.__class__ = _Readback
            self._offscreen._renderer._program_cache = ShaderProgramCache(shader_dir=str(_SHADER_DIR))
        elif (self._offscreen.viewport_width, self._offscreen.viewport_height) != (width, height):
            self._offscreen.viewport_width = width
            self._offscreen.viewport_height = height
        return self._offscreen

    def _mesh_buffers(self, obj: PlacedObject) -> _MeshBuffers:
        if obj.instance_id == 0:
            # Distractors are new primitives in every scene: not cached, and shaded with plain
            # vertex normals (their boxes are built with unshared corners, so they stay sharp).
            return _mesh_buffers(obj.model.mesh, crease_aware=False)
        key = id(obj.model)
        entry = self._buffers.get(key)
        if entry is None or entry[0] is not obj.model:
            if len(self._buffers) >= _MESH_CACHE_SIZE:
                self._buffers.pop(next(iter(self._buffers)))
            entry = (obj.model, _mesh_buffers(obj.model.mesh))
            self._buffers[key] = entry
        return entry[1]

    def _build(self, scene: SceneDescription) -> _BuiltScene:
        if self._built_for is scene:
            return self._built
        pr_scene = pyrender.Scene(bg_color=(0.0, 0.0, 0.0, 0.0), ambient_light=np.asarray(scene.ambient, float))
        nodes = []
        for obj in scene.objects:
            buffers = self._mesh_buffers(obj)
            primitive = pyrender.Primitive(
                positions=buffers.positions,
                normals=buffers.normals,
                texcoord_0=_texcoords(buffers.positions, obj.material),
                indices=buffers.faces,
                material=_pyrender_material(obj.material),
                mode=GLTF.TRIANGLES,
            )
            nodes.append(pr_scene.add(pyrender.Mesh([primitive]), pose=obj.pose))
        table_node = None
        if scene.table is not None:
            table_node = pr_scene.add(self._table_mesh(scene.table), pose=scene.table.pose)
        for light in scene.lights:
            if light.kind == "directional":
                pr_light = pyrender.DirectionalLight(color=light.color, intensity=light.intensity)
            elif light.kind == "point":
                pr_light = pyrender.PointLight(color=light.color, intensity=light.intensity)
            else:
                pr_light = pyrender.SpotLight(
                    color=light.color,
                    intensity=light.intensity,
                    innerConeAngle=light.inner_cone,
                    outerConeAngle=light.outer_cone,
                )
            pr_scene.add(pr_light, pose=_light_pose(light.position, light.direction))
        K = scene.K
        camera = pyrender.IntrinsicsCamera(
            fx=K[0, 0], fy=K[1, 1], cx=K[0, 2] + 0.5, cy=K[1, 2] + 0.5, znear=self.znear, zfar=self.zfar
        )
        pr_scene.add(camera, pose=_OPENGL_FROM_OPENCV)
        self._built_for = scene
        self._built = _BuiltScene(
            scene=pr_scene,
            labelled={o.instance_id: n for n, o in zip(nodes, scene.objects) if o.instance_id > 0},
            distractors=[n for n, o in zip(nodes, scene.objects) if o.instance_id == 0],
            table=[] if table_node is None else [table_node],
            camera=camera,
        )
        return self._built

    @staticmethod
    def _table_mesh(table: TablePlane) -> pyrender.Mesh:
        # A grid rather than one quad: lighting is evaluated per vertex, and the fall-off of point
        # and spot lights across the table needs vertices to show.
        h, n = table.half_size, _TABLE_GRID
        ticks = np.linspace(-h, h, n + 1)
        gx, gz = np.meshgrid(ticks, ticks)
        positions = np.stack([gx.ravel(), np.zeros(gx.size), gz.ravel()], axis=1).astype(np.float32)
        normals = np.tile(np.array([0.0, 1.0, 0.0], dtype=np.float32), (len(positions), 1))
        i, j = np.meshgrid(np.arange(n), np.arange(n))
        v00 = (j * (n + 1) + i).ravel()
        v01, v10, v11 = v00 + 1, v00 + n + 1, v00 + n + 2
        # Counter-clockwise seen from +y, so the top is the front face.
        faces = np.concatenate([np.stack([v00, v10, v11], 1), np.stack([v00, v11, v01], 1)]).astype(np.uint32)
        primitive = pyrender.Primitive(
            positions=positions,
            normals=normals,
            texcoord_0=_texcoords(positions, table.material),
            indices=faces,
            material=_pyrender_material(table.material),
            mode=GLTF.TRIANGLES,
        )
        return pyrender.Mesh([primitive])

    # ------------------------------------------------------------------ passes
    def render_labels(self, scene: SceneDescription) -> LabelRender:
        """Label pass, plus a cropped label pass for the amodal mask of each labelled object that
        something may hide.

        An object is possibly occluded when, inside its projected bounding box, another labelled
        object or a distractor shows at a depth smaller than the object's farthest vertex. When
        none does, its amodal mask equals its visible mask and no extra pass is drawn. The table
        never counts: objects stand on it.

        Args:
            scene: the scene.

        Returns:
            instance map, depth and amodal masks; see :class:`LabelRender`.
        """
        H, W = scene.image_size
        built = self._build(scene)
        pr_scene, labelled, camera = built.scene, built.labelled, built.camera
        # Red carries the instance id; green marks distractors (mask 0, but they occlude).
        seg_map = {node: (iid, 0, 0) for iid, node in labelled.items()}
        seg_map.update({node: (0, 1, 0) for node in built.distractors})
        seg_map.update({node: (0, 0, 0) for node in built.table})
        offscreen = self._viewport(W, H)
        camera.cx, camera.cy = scene.K[0, 2] + 0.5, scene.K[1, 2] + 0.5
        color, depth = offscreen.render(pr_scene, flags=pyrender.RenderFlags.SEG, seg_node_map=seg_map)
        instance_map = np.ascontiguousarray(color[..., 0])
        distractor = color[..., 1] > 0
        depth = np.ascontiguousarray(depth, dtype=np.float32)
        objects = scene.labelled
        amodal = np.zeros((len(objects), H, W), dtype=bool)
        for k, obj in enumerate(objects):
            box, z_far = _projected_box(obj, scene.K, (H, W))
            if box is None:
                continue
            x0, y0, x1, y1 = box
            crop = (slice(y0, y1 + 1), slice(x0, x1 + 1))
            ids = instance_map[crop]
            hides = ((ids > 0) & (ids != obj.instance_id)) | distractor[crop]
            if not np.any(hides & (depth[crop] < z_far)):
                amodal[k] = instance_map == obj.instance_id
                continue
            offscreen = self._viewport(x1 - x0 + 1, y1 - y0 + 1)
            camera.cx, camera.cy = scene.K[0, 2] - x0 + 0.5, scene.K[1, 2] - y0 + 0.5
            alone, _ = offscreen.render(
                pr_scene, flags=pyrender.RenderFlags.SEG, seg_node_map={labelled[obj.instance_id]: (255, 0, 0)}
            )
            amodal[k][crop] = alone[..., 0] > 0
        camera.cx, camera.cy = scene.K[0, 2] + 0.5, scene.K[1, 2] + 0.5
        return LabelRender(instance_map=instance_map, depth=depth, amodal=amodal)

    def render_rgb(self, scene: SceneDescription) -> np.ndarray:
        """Lit, antialiased pass composited over the scene's background.

        Args:
            scene: the scene.

        Returns:
            (H, W, 3) uint8 RGB image.
        """
        H, W = scene.image_size
        built = self._build(scene)
        pr_scene, camera = built.scene, built.camera
        camera.cx, camera.cy = scene.K[0, 2] + 0.5, scene.K[1, 2] + 0.5
        offscreen = self._viewport(W, H)
        rgba, _ = offscreen.render(pr_scene, flags=pyrender.RenderFlags.RGBA)
        # The resolve of the multisampled buffer averages colour and alpha over the samples with
        # a transparent black clear colour, so rgb is premultiplied by the coverage alpha:
        # out = rgb + (1 - alpha) * background, in saturating uint8 arithmetic.
        transparency = cv2.cvtColor(255 - rgba[..., 3], cv2.COLOR_GRAY2RGB)
        behind = cv2.multiply(scene.background, transparency, scale=1.0 / 255.0)
        return cv2.add(np.ascontiguousarray(rgba[..., :3]), behind)

    def close(self) -> None:
        """Release the OpenGL context (a new one is created on the next render)."""
        if self._offscreen is not None:
            self._offscreen.delete()
            self._offscreen = None
        self._built_for = None
        self._built = None


_SHARED: SceneRenderer | None = None


def shared_renderer() -> SceneRenderer:
    """The process-wide renderer (pyrender supports one OffscreenRenderer per process)."""
    global _SHARED
    if _SHARED is None:
        _SHARED = SceneRenderer()
    return _SHARED
