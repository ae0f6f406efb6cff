"""Offscreen rendering of a :class:`~posenet.render.scene.SceneDescription` with pyrender.

Two passes per image:

- a **label pass** with ``RenderFlags.SEG`` into a single-sample framebuffer: each pixel holds
  exactly one surface, sampled at the pixel centre. Its colours encode the instance ids and its
  depth is the label depth from which object coordinates are computed;
- a **lit pass** (antialiased by pyrender's 4x multisampling) for the RGB image, composited over
  the background with the coverage alpha.

Amodal masks (the full silhouette of each labelled object, as if it were alone) come from the
visible mask when nothing can hide the object, else from a further label pass of the object
alone, drawn only into its projected bounding box: a viewport of that size keeps the pass to a
few milliseconds, and the rasteriser is the one that drew the visible mask, so the visible mask
is always a subset of the amodal mask.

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
from collections import Counter, OrderedDict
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

from posenet.render.scene import PlacedObject, SceneDescription, SurfaceMaterial  # noqa: E402

__all__ = ["ANTIALIASING", "LabelRender", "SceneRenderer", "crease_normals", "shared_renderer"]

ANTIALIASING = ("msaa", "edges")

_SHADER_DIR = Path(__file__).resolve().parent / "shaders"
_OPENGL_FROM_OPENCV = np.diag([1.0, -1.0, -1.0, 1.0])
_MESH_CACHE_SIZE = 512
_TABLE_GRID = 16
# Textures are a planar projection of the object frame onto this plane (rows: u and v axes,
# orthonormal). Its normal (1, 1, 1) / sqrt(3) is oblique to every axis-aligned face, so no box
# face is textured edge-on; per image, the material rotates and scales the pattern in the plane.
_TEXTURE_PLANE = np.array([[1.0, -1.0, 0.0], [1.0, 1.0, -2.0]]) / np.sqrt([[2.0], [6.0]])
_HIDDEN_MATERIAL = pyrender.MetallicRoughnessMaterial(doubleSided=False)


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


def _edges(labels: LabelRender) -> np.ndarray:
    """(H, W) bool: pixels whose right or lower neighbour shows another instance, or a surface
    more than 1% nearer or farther (silhouettes against the table, the background and each
    other, and self-occlusion edges)."""
    depth, ids = labels.depth, labels.instance_map
    edges = np.zeros(ids.shape, dtype=bool)
    for axis in (0, 1):
        a = [slice(None), slice(None)]
        b = [slice(None), slice(None)]
        a[axis], b[axis] = slice(0, -1), slice(1, None)
        a, b = tuple(a), tuple(b)
        jump = (ids[a] != ids[b]) | (
            np.abs(depth[a] - depth[b]) > 0.01 * np.maximum(depth[a], depth[b])
        )
        edges[a] |= jump
    return edges


class _Readback(Renderer):
    """pyrender's renderer with leaner label passes and read-back.

    - Label passes (``RenderFlags.SEG``) draw straight into pyrender's single-sample
      framebuffer: pyrender draws them into its 4x multisampled one with multisampling off, so
      every sample holds the pixel-centre value anyway, and then pays for clearing and resolving
      four samples per pixel.
    - pyrender always reads and linearises depth with boolean-index numpy passes; posenet's lit
      pass needs no depth, and its label passes convert depth in a few whole-array operations.
    - Hidden meshes (models the current image does not use) are skipped before the depth sort,
      which would otherwise pose every cached model in every pass.
    - The GL context is synchronised with the scene (meshes and textures added or deleted) only
      after :class:`SceneRenderer` changed the scene (``scene_changed``), not in every pass:
      pyrender walks every cached mesh's material for that.

    Together these halve the cost of a label pass on llvmpipe. Only the four methods below
    differ, and the class adds no state but the ``scene_changed`` flag; the framebuffers are
    pyrender's own.
    """

    scene_changed = True
    # False: the lit pass too draws into the single-sample framebuffer (``antialiasing="edges"``).
    multisample_lit = True

    def _update_context(self, scene, flags):
        if self.scene_changed:
            super()._update_context(scene, flags)
            self.scene_changed = False

    def _sorted_mesh_nodes(self, scene):
        camera = scene.get_pose(scene.main_camera_node)[:3, 3]
        shown = [node for node in scene.mesh_nodes if node.mesh.is_visible]
        # Opaque far to near, then transparent far to near, as pyrender does.
        return sorted(
            shown,
            key=lambda n: (
                n.mesh.is_transparent,
                -np.linalg.norm(scene.get_pose(n)[:3, 3] - camera),
            ),
        )

    def _single_sample(self, flags) -> bool:
        return bool(flags & RenderFlags.SEG) or not self.multisample_lit

    def _configure_forward_pass_viewport(self, flags):
        super()._configure_forward_pass_viewport(flags)
        if self._single_sample(flags) and flags & RenderFlags.OFFSCREEN:
            GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, self._main_fb)

    def _read_main_framebuffer(self, scene, flags):
        width, height = self._main_fb_dims
        label_pass = bool(flags & RenderFlags.SEG)
        if not self._single_sample(flags):
            GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self._main_fb_ms)
            GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, self._main_fb)
            GL.glBlitFramebuffer(
                0, 0, width, height, 0, 0, width, height, GL.GL_COLOR_BUFFER_BIT, GL.GL_LINEAR
            )
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self._main_fb)
        channels, fmt = (4, GL.GL_RGBA) if flags & RenderFlags.RGBA else (3, GL.GL_RGB)
        color = np.frombuffer(
            GL.glReadPixels(0, 0, width, height, fmt, GL.GL_UNSIGNED_BYTE), dtype=np.uint8
        )
        # OpenGL's rows run bottom-up. cv2.flip makes a contiguous top-down copy in one pass; a
        # [::-1] view would make every later copy of a channel take numpy's slow strided path.
        color = cv2.flip(color.reshape(height, width, channels), 0)
        if not label_pass:
            return color, None
        window = np.frombuffer(
            GL.glReadPixels(0, 0, width, height, GL.GL_DEPTH_COMPONENT, GL.GL_FLOAT),
            dtype=np.float32,
        ).reshape(height, width)
        window = cv2.flip(window, 0)
        camera = scene.main_camera_node.camera
        near, far = np.float32(camera.znear), np.float32(camera.zfar)
        # Window depth d in [0, 1] to eye depth z of the perspective projection,
        # z = n f / (f - d (f - n)); d = 1 is the clear value.
        depth = window * (near - far)
        depth += far
        np.divide(near * far, depth, out=depth)
        depth[window == 1.0] = 0.0
        return color, depth


class _OrderedScene(pyrender.Scene):
    """pyrender's Scene, its lights and meshes iterated in the order they were added.

    pyrender keeps them in Python sets of nodes, hashed by memory address, and binds the lights to
    the shader's arrays in that order: the lit pass sums the lights in another order in another
    process, and a few pixels differ by one grey level between two runs of the same seed. In
    insertion order (the scene description's), the same scene gives the same bytes in any
    process, whatever the memory layout or ``PYTHONHASHSEED``; the mesh order breaks ties in
    :meth:`_Readback._sorted_mesh_nodes` the same way.
    """

    def __init__(self, **kwargs) -> None:
        # Node -> None: a dict keeps insertion order and finds a node in O(1) for removal.
        self._order: dict[pyrender.Node, None] = {}
        super().__init__(**kwargs)

    def add_node(self, node: pyrender.Node, parent_node: pyrender.Node | None = None) -> None:
        super().add_node(node, parent_node=parent_node)
        self._order[node] = None

    def _remove_node(self, node: pyrender.Node) -> None:
        # pyrender removes a node's children through this method too.
        super()._remove_node(node)
        self._order.pop(node, None)

    def clear(self) -> None:
        super().clear()
        self._order = {}

    @property
    def light_nodes(self) -> list[pyrender.Node]:
        return [node for node in self._order if node.light is not None]

    @property
    def mesh_nodes(self) -> list[pyrender.Node]:
        return [node for node in self._order if node.mesh is not None]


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


def crease_normals(
    vertices: np.ndarray, faces: np.ndarray, crease_deg: float = 30.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertex normals that are smooth across gentle bends and sharp across creases.

    Each face corner gets the area-weighted mean normal of the faces around its vertex whose
    normals are within ``crease_deg`` of its own face's; corners of a vertex that end up with
    the same normal share one output vertex.

    Args:
        vertices: (V, 3) positions.
        faces: (F, 3) vertex indices, counter-clockwise seen from outside.
        crease_deg: largest angle between face normals that is smoothed over.

    Returns:
        positions (V', 3), unit normals (V', 3) and faces (F, 3) into them; every face keeps its
        corner positions exactly.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    tri = vertices[faces]
    weighted = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # length = 2 x area
    unit = weighted / np.maximum(np.linalg.norm(weighted, axis=1), 1e-300)[:, None]
    corner_vertex = faces.ravel()
    corner_face = np.repeat(np.arange(len(faces)), 3)
    # All pairs of corners that share a vertex, from the corners sorted by vertex.
    order = np.argsort(corner_vertex, kind="stable")
    sorted_vertex = corner_vertex[order]
    starts = np.flatnonzero(np.r_[True, sorted_vertex[1:] != sorted_vertex[:-1]])
    sizes = np.diff(np.r_[starts, len(order)])
    group = np.repeat(np.arange(len(starts)), sizes)
    valence = sizes[group]
    first = np.repeat(np.arange(len(order)), valence)
    second = (
        np.repeat(starts[group], valence)
        + np.arange(len(first))
        - np.repeat(np.cumsum(valence) - valence, valence)
    )
    face_a, face_b = corner_face[order[first]], corner_face[order[second]]
    keep = np.einsum("ij,ij->i", unit[face_a], unit[face_b]) > np.cos(np.radians(crease_deg))
    sums = np.stack(
        [
            np.bincount(first[keep], weights=weighted[face_b[keep], c], minlength=len(order))
            for c in range(3)
        ],
        axis=1,
    )
    normals = np.empty_like(sums)
    normals[order] = sums / np.maximum(np.linalg.norm(sums, axis=1), 1e-300)[:, None]
    # Merge the corners of a vertex whose normals agree (to 1e-5).
    quantised = np.round(normals * 1e5).astype(np.int64)
    merged = np.lexsort((quantised[:, 2], quantised[:, 1], quantised[:, 0], corner_vertex))
    new = np.r_[
        True,
        (corner_vertex[merged][1:] != corner_vertex[merged][:-1])
        | np.any(quantised[merged][1:] != quantised[merged][:-1], axis=1),
    ]
    index = np.empty(len(merged), dtype=np.int64)
    index[merged] = np.cumsum(new) - 1
    kept = merged[new]
    return vertices[corner_vertex[kept]], normals[kept], index.reshape(-1, 3)


def _mesh_buffers(model_mesh) -> _MeshBuffers:
    positions, normals, faces = crease_normals(model_mesh.vertices, model_mesh.faces)
    positions, normals, faces = (
        positions.astype(np.float32),
        normals.astype(np.float32),
        faces.astype(np.uint32),
    )
    if not model_mesh.is_volume:
        # Open or inconsistently wound meshes are seen from both sides. pyrender always culls
        # back faces in its label pass, so both sides are drawn as explicit triangles with their
        # own outward normals, and both passes see the same surfaces.
        offset = np.uint32(len(positions))
        positions = np.concatenate([positions, positions])
        normals = np.concatenate([normals, -normals])
        faces = np.concatenate([faces, faces[:, ::-1] + offset])
    return _MeshBuffers(positions, normals, faces)


def _pyrender_material(
    material: SurfaceMaterial, texture_scale: float = 1.0
) -> pyrender.MetallicRoughnessMaterial:
    """pyrender's material for a surface; ``texture_scale`` multiplies the texture frequency
    (the table's grid is a unit square scaled by its node)."""
    texture = None
    transform = [0.0, 0.0, 0.0]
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
        frequency = material.texture_scale * texture_scale
        transform = [
            frequency * np.cos(material.texture_angle),
            frequency * np.sin(material.texture_angle),
            0.0,
        ]
    return pyrender.MetallicRoughnessMaterial(
        baseColorFactor=[*map(float, material.base_color), 1.0],
        metallicFactor=float(material.metallic),
        roughnessFactor=float(material.roughness),
        # posenet's shaders emit no light: this vec3 uniform carries the texture's rotation and
        # frequency to mesh.vert instead (pyrender binds no other free per-material value).
        emissiveFactor=transform,
        baseColorTexture=texture,
        doubleSided=False,
    )


def _mesh(
    buffers: _MeshBuffers, texcoords: np.ndarray, material: pyrender.Material
) -> pyrender.Mesh:
    primitive = pyrender.Primitive(
        positions=buffers.positions,
        normals=buffers.normals,
        texcoord_0=texcoords,
        indices=buffers.faces,
        material=material,
        mode=GLTF.TRIANGLES,
    )
    return pyrender.Mesh([primitive])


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


def _silhouette_bound(obj: PlacedObject, K: np.ndarray, size: tuple[int, int]):
    """Where the object can cover pixel centres, and how far it reaches.

    Returns:
        None when it projects outside the image, else the inclusive pixel box (x0, y0, x1, y1),
        the convex hull of its projected vertices as a mask over that box (a superset of its
        silhouette), and the largest depth of its vertices.
    """
    H, W = size
    # The projected hull and the largest depth are those of the hull's vertices.
    points = obj.model.hull_vertices @ obj.R.T + obj.t
    z = points[:, 2]
    if np.any(z <= 1e-6):
        return (0, 0, W - 1, H - 1), np.ones((H, W), dtype=bool), float(z.max())
    uv = (points[:, :2] / z[:, None]) @ K[:2, :2].T + K[:2, 2]
    lo = np.floor(uv.min(axis=0)).astype(int)
    hi = np.ceil(uv.max(axis=0)).astype(int)
    x0, y0 = max(lo[0], 0), max(lo[1], 0)
    x1, y1 = min(hi[0], W - 1), min(hi[1], H - 1)
    if x0 > x1 or y0 > y1:
        return None
    hull = cv2.convexHull((uv - [x0, y0]).astype(np.float32))
    region = np.zeros((y1 - y0 + 1, x1 - x0 + 1), dtype=np.uint8)
    # A one-pixel outline on top of the filled hull keeps the superset at rounding edges.
    cv2.fillConvexPoly(region, np.round(hull).astype(np.int32), 1)
    cv2.polylines(region, [np.round(hull).astype(np.int32)], True, 1, thickness=3)
    return (x0, y0, x1, y1), region.astype(bool), float(z.max())


class SceneRenderer:
    """Renders scene descriptions into label maps and RGB images.

    The pyrender OffscreenRenderer is created on first use in the calling process (so a renderer
    built before a fork or a spawn is harmless) and resized as images of other sizes come in.
    One pyrender scene lives as long as the renderer: each labelled model's mesh is uploaded
    once, then shown, posed and given the image's material whenever a scene uses it, and hidden
    otherwise (uploading meshes every image cost about a tenth of the frame time). Distractors
    and lights are added per image. A scene description is treated as immutable once drawn.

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
        self._reset_scene()

    def _reset_scene(self) -> None:
        self._scene = _OrderedScene(bg_color=(0.0, 0.0, 0.0, 0.0))
        self._camera = pyrender.IntrinsicsCamera(
            fx=1.0, fy=1.0, cx=0.0, cy=0.0, znear=self.znear, zfar=self.zfar
        )
        self._scene.add(self._camera, pose=_OPENGL_FROM_OPENCV)
        # (id(model), occurrence in the image) -> (model, node); least recently used first.
        self._cached: OrderedDict[tuple[int, int], tuple[object, pyrender.Node]] = OrderedDict()
        self._transient: list[pyrender.Node] = []
        self._table: pyrender.Node | None = None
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
            self._offscreen._renderer._program_cache = ShaderProgramCache(
                shader_dir=str(_SHADER_DIR)
            )
        elif (self._offscreen.viewport_width, self._offscreen.viewport_height) != (width, height):
            self._offscreen.viewport_width = width
            self._offscreen.viewport_height = height
        return self._offscreen

    def _model_node(self, obj: PlacedObject, occurrence: int) -> pyrender.Node:
        key = (id(obj.model), occurrence)
        entry = self._cached.get(key)
        if entry is None or entry[0] is not obj.model:
            buffers = _mesh_buffers(obj.model.mesh)
            texcoords = (buffers.positions @ _TEXTURE_PLANE.T).astype(np.float32)
            node = self._scene.add(_mesh(buffers, texcoords, _HIDDEN_MATERIAL))
            if entry is not None:
                self._scene.remove_node(entry[1])
            entry = (obj.model, node)
            self._cached[key] = entry
        self._cached.move_to_end(key)
        return entry[1]

    def _build(self, scene: SceneDescription) -> _BuiltScene:
        if self._built_for is scene:
            return self._built
        pr_scene = self._scene
        for node in self._transient:
            pr_scene.remove_node(node)
        self._transient = []
        for _, node in self._cached.values():
            node.mesh.is_visible = False
            # A hidden mesh keeps no texture alive in the GL context.
            node.mesh.primitives[0].material = _HIDDEN_MATERIAL
        labelled, distractors, occurrences = {}, [], Counter()
        for obj in scene.objects:
            material = _pyrender_material(obj.material)
            if obj.instance_id > 0:
                node = self._model_node(obj, occurrences[id(obj.model)])
                occurrences[id(obj.model)] += 1
                node.mesh.primitives[0].material = material
                node.mesh.is_visible = True
                pr_scene.set_pose(node, obj.pose)
                labelled[obj.instance_id] = node
            else:
                buffers = _mesh_buffers(obj.model.mesh)
                texcoords = (buffers.positions @ _TEXTURE_PLANE.T).astype(np.float32)
                node = pr_scene.add(_mesh(buffers, texcoords, material), pose=obj.pose)
                self._transient.append(node)
                distractors.append(node)
        while len(self._cached) > _MESH_CACHE_SIZE:
            _, (_, node) = self._cached.popitem(last=False)
            pr_scene.remove_node(node)
        table = []
        if scene.table is not None:
            if self._table is None:
                self._table = pr_scene.add(self._table_mesh())
            half = scene.table.half_size
            self._table.mesh.primitives[0].material = _pyrender_material(
                scene.table.material, texture_scale=half
            )
            self._table.mesh.is_visible = True
            pr_scene.set_pose(self._table, scene.table.pose @ np.diag([half, 1.0, half, 1.0]))
            table.append(self._table)
        elif self._table is not None:
            self._table.mesh.is_visible = False
            self._table.mesh.primitives[0].material = _HIDDEN_MATERIAL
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
            self._transient.append(
                pr_scene.add(pr_light, pose=_light_pose(light.position, light.direction))
            )
        pr_scene.ambient_light = np.asarray(scene.ambient, dtype=float)
        if self._offscreen is not None:
            self._offscreen._renderer.scene_changed = True
        K = scene.K
        self._camera.fx, self._camera.fy = K[0, 0], K[1, 1]
        self._built_for = scene
        self._built = _BuiltScene(
            scene=pr_scene,
            labelled=labelled,
            distractors=distractors,
            table=table,
            camera=self._camera,
        )
        return self._built

    @staticmethod
    def _table_mesh() -> pyrender.Mesh:
        # A unit grid (scaled by the node to the table's size) rather than one quad: lighting is
        # evaluated per vertex, and the fall-off of point and spot lights needs vertices to show.
        n = _TABLE_GRID
        ticks = np.linspace(-1.0, 1.0, n + 1)
        gx, gz = np.meshgrid(ticks, ticks)
        positions = np.stack([gx.ravel(), np.zeros(gx.size), gz.ravel()], axis=1).astype(np.float32)
        normals = np.tile(np.array([0.0, 1.0, 0.0], dtype=np.float32), (len(positions), 1))
        i, j = np.meshgrid(np.arange(n), np.arange(n))
        v00 = (j * (n + 1) + i).ravel()
        v01, v10, v11 = v00 + 1, v00 + n + 1, v00 + n + 2
        # Counter-clockwise seen from +y, so the top is the front face.
        faces = np.concatenate([np.stack([v00, v10, v11], 1), np.stack([v00, v11, v01], 1)]).astype(
            np.uint32
        )
        # The table's texture lies in its x-z plane.
        return _mesh(
            _MeshBuffers(positions, normals, faces), positions[:, [0, 2]].copy(), _HIDDEN_MATERIAL
        )

    # ------------------------------------------------------------------ passes
    def render_labels(self, scene: SceneDescription) -> LabelRender:
        """Label pass, plus a cropped label pass for the amodal mask of each labelled object that
        something may hide.

        An object is possibly occluded when, inside the convex hull of its projected vertices,
        another labelled object or a distractor shows at a depth smaller than the object's
        farthest vertex. When none does, its amodal mask equals its visible mask and no extra
        pass is drawn. The table never counts: objects stand on it.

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
        color, depth = offscreen.render(
            pr_scene, flags=pyrender.RenderFlags.SEG, seg_node_map=seg_map
        )
        instance_map = np.ascontiguousarray(color[..., 0])
        distractor = color[..., 1] > 0
        depth = np.ascontiguousarray(depth, dtype=np.float32)
        objects = scene.labelled
        amodal = np.zeros((len(objects), H, W), dtype=bool)
        for k, obj in enumerate(objects):
            bound = _silhouette_bound(obj, scene.K, (H, W))
            if bound is None:
                continue
            (x0, y0, x1, y1), region, z_far = bound
            crop = (slice(y0, y1 + 1), slice(x0, x1 + 1))
            ids = instance_map[crop]
            hides = ((ids > 0) & (ids != obj.instance_id)) | distractor[crop]
            if not np.any(hides & region & (depth[crop] < z_far)):
                amodal[k] = instance_map == obj.instance_id
                continue
            offscreen = self._viewport(x1 - x0 + 1, y1 - y0 + 1)
            camera.cx, camera.cy = scene.K[0, 2] - x0 + 0.5, scene.K[1, 2] - y0 + 0.5
            alone, _ = offscreen.render(
                pr_scene,
                flags=pyrender.RenderFlags.SEG,
                seg_node_map={labelled[obj.instance_id]: (255, 0, 0)},
            )
            amodal[k][crop] = alone[..., 0] > 0
        camera.cx, camera.cy = scene.K[0, 2] + 0.5, scene.K[1, 2] + 0.5
        return LabelRender(instance_map=instance_map, depth=depth, amodal=amodal)

    def render_rgb(
        self, scene: SceneDescription, antialiasing: str = "msaa", labels: LabelRender | None = None
    ) -> np.ndarray:
        """Lit, antialiased pass composited over the scene's background.

        Args:
            scene: the scene.
            antialiasing: ``"msaa"``: pyrender's 4x multisampling; ``"edges"``: a single-sample
                pass whose pixels along silhouettes and depth edges (found in the label pass)
                are replaced by a 3x3 Gaussian blur. On llvmpipe multisampling costs about a
                third of the lit pass at 640x480, the edge filter a tenth of that.
            labels: this scene's label render, which ``"edges"`` reads (drawn if None).

        Returns:
            (H, W, 3) uint8 RGB image.
        """
        if antialiasing not in ANTIALIASING:
            raise ValueError(
                f"antialiasing: expected one of {list(ANTIALIASING)}, got {antialiasing!r}"
            )
        H, W = scene.image_size
        if antialiasing == "edges" and labels is None:
            labels = self.render_labels(scene)
        built = self._build(scene)
        pr_scene, camera = built.scene, built.camera
        camera.cx, camera.cy = scene.K[0, 2] + 0.5, scene.K[1, 2] + 0.5
        offscreen = self._viewport(W, H)
        offscreen._renderer.multisample_lit = antialiasing == "msaa"
        rgba, _ = offscreen.render(pr_scene, flags=pyrender.RenderFlags.RGBA)
        # The resolve of the multisampled buffer averages colour and alpha over the samples with
        # a transparent black clear colour, so rgb is premultiplied by the coverage alpha:
        # out = rgb + (1 - alpha) * background, in saturating uint8 arithmetic.
        transparency = cv2.cvtColor(cv2.bitwise_not(rgba[..., 3]), cv2.COLOR_GRAY2RGB)
        behind = cv2.multiply(scene.background, transparency, scale=1.0 / 255.0)
        rgb = cv2.add(cv2.cvtColor(rgba, cv2.COLOR_RGBA2RGB), behind)
        if antialiasing == "edges":
            edges = cv2.dilate(_edges(labels).astype(np.uint8), np.ones((2, 2), np.uint8))
            # A masked copy, not boolean indexing, which scans the whole mask twice.
            rgb = cv2.copyTo(cv2.GaussianBlur(rgb, (3, 3), 0.7), edges, rgb)
        return rgb

    def close(self) -> None:
        """Release the OpenGL context (a new one is created on the next render)."""
        if self._offscreen is not None:
            self._offscreen.delete()
            self._offscreen = None
        self._reset_scene()


_SHARED: SceneRenderer | None = None


def shared_renderer() -> SceneRenderer:
    """The process-wide renderer (pyrender supports one OffscreenRenderer per process)."""
    global _SHARED
    if _SHARED is None:
        _SHARED = SceneRenderer()
    return _SHARED
