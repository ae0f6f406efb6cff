"""Renderer conventions, checked against analytic geometry and cv2."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import trimesh

from posenet.assets.model import ObjectModel
from posenet.render.renderer import crease_normals, shared_renderer
from posenet.render.scene import Light, PlacedObject, SceneDescription, SurfaceMaterial, TablePlane

K = np.array([[150.0, 0.0, 63.5], [0.0, 150.0, 47.5], [0.0, 0.0, 1.0]])
SIZE = (96, 128)


def _model(mesh: trimesh.Trimesh, name: str = "m", obj_id: int = 1) -> ObjectModel:
    return ObjectModel(name=name, obj_id=obj_id, mesh=mesh)


def _scene(objects, table=None, background=None, size=SIZE, K_=K) -> SceneDescription:
    return SceneDescription(
        K=K_,
        image_size=size,
        objects=objects,
        table=table,
        background=background,
        lights=[Light("directional", direction=np.array([0.0, 0.5, 1.0]))],
    )


def test_label_depth_is_the_plane_at_opencv_pixel_centres():
    # A tilted square whose depth varies across the image: a half-pixel offset would show as a
    # depth error of |dz/du| / 2, here about 1 mm.
    plane = trimesh.Trimesh(
        vertices=[[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], faces=[[0, 1, 2], [0, 2, 3]]
    )
    tilt = trimesh.transformations.rotation_matrix(np.deg2rad(35), [0, 1, 0])[:3, :3]
    # Face the camera: the square's normal +z must point toward -z (the camera).
    R = tilt @ np.diag([1.0, -1.0, -1.0])
    t = np.array([0.02, -0.01, 1.0])
    render = shared_renderer().render_labels(_scene([PlacedObject(_model(plane), R, t, 1)]))
    n = R[:, 2]
    v, u = np.mgrid[0 : SIZE[0], 0 : SIZE[1]]
    rays = np.stack(
        [(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, dtype=float)], -1
    )
    expected = (n @ t) / (rays @ n)
    assert np.all(render.instance_map == 1)
    np.testing.assert_allclose(render.depth, expected, atol=2e-5)


def test_small_sphere_projects_where_cv2_projects_its_centre():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.02)
    centre = np.array([0.07, -0.03, 0.8])
    render = shared_renderer().render_labels(
        _scene([PlacedObject(_model(sphere), np.eye(3), centre, 1)])
    )
    v, u = np.nonzero(render.instance_map == 1)
    projected, _ = cv2.projectPoints(centre[None], np.zeros(3), np.zeros(3), K, None)
    np.testing.assert_allclose([u.mean(), v.mean()], projected.reshape(2), atol=0.15)


def _two_boxes():
    front = PlacedObject(
        _model(trimesh.creation.box((0.1, 0.1, 0.1)), "front"), np.eye(3), [0.0, 0.0, 0.7], 1
    )
    back = PlacedObject(
        _model(trimesh.creation.box((0.2, 0.2, 0.1)), "back", 2), np.eye(3), [0.05, 0.0, 1.0], 2
    )
    return front, back


def test_amodal_mask_is_the_object_rendered_alone():
    front, back = _two_boxes()
    renderer = shared_renderer()
    both = renderer.render_labels(_scene([front, back]))
    alone = renderer.render_labels(_scene([PlacedObject(back.model, back.R, back.t, 1)]))
    assert np.array_equal(both.amodal[1], alone.instance_map == 1)
    assert np.array_equal(both.amodal[0], both.instance_map == 1)
    visible_back = both.instance_map == 2
    assert visible_back.sum() < both.amodal[1].sum()  # partly hidden
    assert not np.any(visible_back & ~both.amodal[1])


def test_distractors_and_table_occlude_with_depth_but_mask_zero():
    front, back = _two_boxes()
    distractor = PlacedObject(front.model, front.R, front.t, 0)
    labelled = PlacedObject(back.model, back.R, back.t, 1)
    # The table is the plane z = 1.3 facing the camera (its y axis is the normal).
    table_R = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    table = TablePlane(R=table_R, t=[0.0, 0.0, 1.3], half_size=2.0)
    render = shared_renderer().render_labels(_scene([distractor, labelled], table=table))
    assert set(np.unique(render.instance_map)) == {0, 1}
    hidden = render.amodal[0] & (render.instance_map == 0)
    assert hidden.any()
    np.testing.assert_allclose(render.depth[hidden], 0.65, atol=1e-4)  # the distractor's front face
    assert np.all(render.depth > 0)  # the table fills the rest
    np.testing.assert_allclose(
        render.depth[~render.amodal[0] & (render.depth > 1.2)], 1.3, atol=1e-4
    )


def test_open_mesh_is_drawn_from_both_sides():
    # A single square whose normal points away from the camera: culled by a one-sided renderer.
    square = trimesh.Trimesh(
        vertices=[[-0.1, -0.1, 0], [0.1, -0.1, 0], [0.1, 0.1, 0], [-0.1, 0.1, 0]],
        faces=[[0, 1, 2], [0, 2, 3]],
    )
    assert not square.is_volume and square.face_normals[0, 2] > 0
    scene = _scene([PlacedObject(_model(square), np.eye(3), [0.0, 0.0, 0.8], 1)])
    render = shared_renderer().render_labels(scene)
    drawn = render.instance_map == 1
    assert drawn.sum() > 0.9 * (0.2 * 150 / 0.8) ** 2
    np.testing.assert_allclose(render.depth[drawn], 0.8, atol=1e-5)
    assert np.array_equal(render.amodal[0], drawn)
    rgb = shared_renderer().render_rgb(scene)
    assert rgb[drawn].mean() > 20  # lit from the camera's side, not black (background is black)


def test_rgb_shows_the_background_where_nothing_is_drawn():
    front, _ = _two_boxes()
    background = np.zeros((*SIZE, 3), np.uint8)
    background[..., 1] = 200
    scene = _scene([front], background=background)
    renderer = shared_renderer()
    rgb = renderer.render_rgb(scene)
    labels = renderer.render_labels(scene)
    empty = cv2.erode((labels.depth == 0).astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    assert np.array_equal(rgb[empty], background[empty])
    inside = cv2.erode(
        (labels.instance_map == 1).astype(np.uint8), np.ones((3, 3), np.uint8)
    ).astype(bool)
    assert np.any(rgb[inside] != background[inside])


def test_textured_material_renders_and_labels_do_not_depend_on_appearance():
    front, back = _two_boxes()
    texture = np.zeros((16, 16, 3), np.uint8)
    texture[:8] = 255  # one black and one white band per tile
    # Tiles of 10 cm: 15 pixels per band on the box's front face at 1 m.
    textured = PlacedObject(
        back.model,
        back.R,
        back.t,
        2,
        SurfaceMaterial(texture=texture, texture_scale=10.0, roughness=1.0),
    )
    renderer = shared_renderer()
    plain = renderer.render_labels(_scene([front, back]))
    fancy_scene = _scene([front, textured])
    fancy = renderer.render_labels(fancy_scene)
    assert np.array_equal(plain.instance_map, fancy.instance_map)
    assert np.array_equal(plain.depth, fancy.depth)
    # Inner pixels of the back box's front face (z = 0.95), away from antialiased edges.
    face = ((fancy.instance_map == 2) & (np.abs(fancy.depth - 0.95) < 1e-4)).astype(np.uint8)
    back_pixels = cv2.erode(face, np.ones((3, 3), np.uint8)).astype(bool)
    plain_rgb = renderer.render_rgb(_scene([front, back]))[back_pixels]
    striped_rgb = renderer.render_rgb(fancy_scene)[back_pixels]
    assert plain_rgb.std() < 5 < 50 < striped_rgb.std()  # a flat face, then the bands


def test_renderer_handles_several_image_sizes_in_one_process():
    front, _ = _two_boxes()
    renderer = shared_renderer()
    for size, K_ in (((48, 64), K * [[0.5], [0.5], [1]]), (SIZE, K)):
        K_ = np.array(K_)
        K_[2] = [0, 0, 1]
        render = renderer.render_labels(_scene([front], size=size, K_=K_))
        assert render.instance_map.shape == size and render.amodal.shape == (1, *size)
        assert renderer.render_rgb(_scene([front], size=size, K_=K_)).shape == (*size, 3)


def test_scene_description_rejects_bad_input():
    front, back = _two_boxes()
    with pytest.raises(ValueError, match="instance ids"):
        _scene([front, PlacedObject(back.model, back.R, back.t, 3)])
    with pytest.raises(ValueError, match="K"):
        SceneDescription(K=np.eye(2), image_size=SIZE, objects=[])
    with pytest.raises(ValueError, match="rotation"):
        PlacedObject(front.model, np.ones((3, 3)), [0, 0, 1], 1)
    with pytest.raises(ValueError, match="light kind"):
        Light("laser")
    with pytest.raises(ValueError, match="background"):
        SceneDescription(K=K, image_size=SIZE, objects=[], background=np.zeros((2, 2, 3), np.uint8))


def test_crease_normals_are_sharp_on_boxes_and_smooth_on_spheres():
    box = trimesh.creation.box((0.1, 0.2, 0.3))
    positions, normals, faces = crease_normals(box.vertices, box.faces)
    assert len(positions) == 24  # 8 corners x 3 faces
    np.testing.assert_allclose(positions[faces], box.vertices[box.faces])
    np.testing.assert_allclose(
        normals[faces], np.repeat(box.face_normals[:, None], 3, axis=1), atol=1e-12
    )
    sphere = trimesh.creation.icosphere(subdivisions=3)
    positions, normals, faces = crease_normals(sphere.vertices, sphere.faces)
    assert len(positions) == len(sphere.vertices)  # no crease: nothing split
    radial = positions / np.linalg.norm(positions, axis=1, keepdims=True)
    assert np.degrees(np.arccos(np.clip((normals * radial).sum(1), -1, 1))).max() < 1.0
    cylinder = trimesh.creation.cylinder(radius=0.05, height=0.1, sections=32)
    positions, normals, faces = crease_normals(cylinder.vertices, cylinder.faces)
    cap = np.abs(cylinder.face_normals[:, 2]) > 0.99
    np.testing.assert_allclose(np.abs(normals[faces[cap]][..., 2]), 1.0, atol=1e-9)  # caps flat
    side = normals[faces[~cap]]
    np.testing.assert_allclose(side[..., 2], 0.0, atol=1e-9)  # sides radial, rims not rounded


def test_results_do_not_depend_on_what_was_drawn_before():
    # The renderer keeps meshes uploaded between images: hidden ones must not show, and a
    # scene must render the same whatever came before it.
    front, back = _two_boxes()
    sphere = PlacedObject(
        _model(trimesh.creation.icosphere(radius=0.05), "sphere", 3), np.eye(3), [0.0, 0.0, 0.6], 1
    )
    renderer = shared_renderer()
    first_labels = renderer.render_labels(_scene([front, back]))
    first_rgb = renderer.render_rgb(_scene([front, back]))
    other = _scene([sphere])
    other_labels = renderer.render_labels(other)
    assert set(np.unique(other_labels.instance_map)) == {0, 1}
    assert np.array_equal(other_labels.instance_map == 1, other_labels.amodal[0])
    again_labels = renderer.render_labels(_scene([front, back]))
    assert np.array_equal(again_labels.instance_map, first_labels.instance_map)
    assert np.array_equal(again_labels.depth, first_labels.depth)
    assert np.array_equal(renderer.render_rgb(_scene([front, back])), first_rgb)


def test_edge_antialiasing_matches_multisampling_away_from_edges():
    front, back = _two_boxes()
    background = np.zeros((*SIZE, 3), np.uint8)
    background[:, :, 2] = 180
    scene = _scene([front, back], background=background)
    renderer = shared_renderer()
    labels = renderer.render_labels(scene)
    msaa = renderer.render_rgb(scene)
    edges = renderer.render_rgb(scene, antialiasing="edges", labels=labels)
    ids = labels.instance_map
    near = np.zeros(SIZE, np.uint8)
    for a, b in (
        ((slice(None), slice(1, None)), (slice(None), slice(0, -1))),
        ((slice(1, None), slice(None)), (slice(0, -1), slice(None))),
    ):
        step = ids[a] != ids[b]
        near[a] |= step
        near[b] |= step
    near = cv2.dilate(near, np.ones((5, 5), np.uint8)).astype(bool)
    assert np.array_equal(edges[~near], msaa[~near])  # interiors shade the same
    # along silhouettes both blend object and background: neither keeps hard steps
    row = SIZE[0] // 2
    for image in (msaa, edges):
        steps = np.abs(np.diff(image[row, :, 2].astype(int)))
        assert steps.max() < 180
    assert np.array_equal(renderer.render_rgb(scene, antialiasing="edges"), edges)
    with pytest.raises(ValueError, match="antialiasing"):
        renderer.render_rgb(scene, antialiasing="fxaa")
