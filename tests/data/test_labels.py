"""Label exactness (procedural and imported meshes), handle visibility, boxes, coordinates."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import trimesh

from posenet.assets.mesh_import import load_mesh_folder
from posenet.assets.procedural import make_instance
from posenet.data.dataset_config import DatasetConfig
from posenet.data.labels import bounding_box, compute_labels, handle_visible, object_coordinates
from posenet.data.synthesis import synthesize_sample
from posenet.geometry.camera import backproject_depth
from posenet.render.renderer import shared_renderer
from posenet.render.scene import PlacedObject, SceneDescription


def _check_exact(sample, tolerance=5e-4, share=0.99, surface_samples=300):
    """Both exactness checks of the issue on every labelled object of a sample."""
    labels = sample.labels
    coords = labels.coords_image()
    for obj in labels.objects:
        visible = labels.mask == obj.instance_id
        v, _ = np.nonzero(visible)
        # posenet.geometry.camera's back-projection (row-major, like the mask), in float64
        camera = backproject_depth(labels.depth_clean.astype(np.float64), labels.K, visible)
        # 1. back-projected depth through the inverse pose equals the stored coordinates
        expected = (obj.R.T @ (camera - obj.t).T).T
        error = np.linalg.norm(expected - coords[visible], axis=1)
        assert np.mean(error < tolerance) >= share, obj.model.name
        # 2. independently: the stored coordinates lie on the mesh surface
        rng = np.random.default_rng(obj.instance_id)
        picked = coords[visible][
            rng.choice(len(v), size=min(surface_samples, len(v)), replace=False)
        ]
        _, distance, _ = trimesh.proximity.closest_point(obj.model.mesh, picked)
        assert np.mean(distance < tolerance) >= share, obj.model.name


def test_labels_are_exact_for_procedural_meshes(tiny_config):
    config = DatasetConfig.from_mapping(
        tiny_config(
            image_size=[120, 160], camera={"fx": 144.4, "fy": 144.4, "cx": 79.5, "cy": 59.5}
        )
    )
    models = [make_instance(c, 0) for c in ("bottle", "bowl", "camera", "can", "laptop", "mug")]
    for seed in range(3):
        sample = synthesize_sample(models, config, np.random.default_rng(seed))
        assert sample.labels.objects
        _check_exact(sample)


def test_labels_are_exact_for_imported_meshes(tmp_path, tiny_config):
    # Three file formats; the open half sphere exercises the two-sided drawing of open meshes.
    make_instance("mug", 3).mesh.export(tmp_path / "mug.obj")
    trimesh.creation.torus(0.06, 0.02).export(tmp_path / "ring.stl")
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.07)
    sphere.update_faces(sphere.triangles_center[:, 1] > 0)
    sphere.remove_unreferenced_vertices()
    sphere.export(tmp_path / "cap.ply")
    models = load_mesh_folder(tmp_path)
    assert not models[0].mesh.is_volume  # cap.ply, first by name
    config = DatasetConfig.from_mapping(
        tiny_config(
            scene={"layout": "random", "object_depth": [0.4, 0.6]},
            models={"source": "mesh_folder", "mesh_dir": str(tmp_path)},
        )
    )
    for seed in range(3):
        sample = synthesize_sample(models, config, np.random.default_rng(seed))
        assert sample.labels.objects
        _check_exact(sample)


def test_foreground_of_mask_coords_and_depth_agree(tiny_config):
    config = DatasetConfig.from_mapping(tiny_config())
    sample = synthesize_sample(
        [make_instance("can", 0), make_instance("bowl", 0)], config, np.random.default_rng(0)
    )
    labels = sample.labels
    fg = labels.mask > 0
    assert np.all(labels.depth[fg] > 0)
    assert np.all(np.linalg.norm(labels.coords, axis=1) > 0)
    assert labels.coords.shape == (fg.sum(), 3)
    coords = labels.coords_image()
    assert np.all(coords[~fg] == 0)


def _mug_scene(handle_direction_camera: np.ndarray):
    """The mug at 0.45 m, seen from the side, rotated so its -x (handle) axis points along
    ``handle_direction_camera``."""
    mug = make_instance("mug", 0)
    assert mug.params["body_outer_radius"] > 0
    minus_x = -np.asarray(handle_direction_camera, float)
    up = np.array([0.0, -1.0, 0.0])  # object y up = camera -y
    z = np.cross(minus_x, up)
    R = np.stack([minus_x, up, z], axis=1)
    K = np.array([[300.0, 0.0, 79.5], [0.0, 300.0, 59.5], [0.0, 0.0, 1.0]])
    obj = PlacedObject(mug, R, np.array([0.0, 0.0, 0.45]), 1)
    return SceneDescription(K=K, image_size=(120, 160), objects=[obj])


def test_handle_visibility_flips_when_the_handle_hides_behind_the_body():
    renderer = shared_renderer()
    results = {}
    for name, direction in {"toward": [0, 0, -1], "away": [0, 0, 1], "left": [-1, 0, 0]}.items():
        scene = _mug_scene(np.array(direction, float))
        labels = compute_labels(scene, renderer.render_labels(scene))
        results[name] = labels.objects[0].handle_visible
        # The handle (beyond the body radius) is on the object's -x side.
        coords = labels.coords_image()[labels.mask == 1]
        radius = np.hypot(coords[:, 0], coords[:, 2])
        assert np.all(
            coords[radius > scene.objects[0].model.params["body_outer_radius"] + 1e-3, 0] < 0
        )
    assert results == {"toward": True, "away": False, "left": True}


def test_handle_visible_rule_and_other_categories():
    mug = make_instance("mug", 0)
    radius = mug.params["body_outer_radius"]
    body = np.tile([radius * 0.9, 0.0, 0.0], (4000, 1))
    handle = np.tile([-(radius + 0.01), 0.0, 0.0], (1, 1))
    assert handle_visible(mug, body) is False
    assert handle_visible(mug, np.concatenate([body, np.repeat(handle, 19, 0)])) is False
    assert handle_visible(mug, np.concatenate([body, np.repeat(handle, 20, 0)])) is True
    # A small mug: 0.5 % of its pixels is enough ...
    small = np.tile([radius * 0.9, 0.0, 0.0], (1000, 1))
    assert (
        handle_visible(mug, np.concatenate([small, np.repeat(handle, 6, 0)])) is True
    )  # 6 >= 5.03
    assert handle_visible(mug, np.concatenate([small, np.repeat(handle, 5, 0)])) is False
    # ... but never fewer than 3 pixels.
    tiny = np.tile([radius * 0.9, 0.0, 0.0], (200, 1))
    assert handle_visible(mug, np.concatenate([tiny, np.repeat(handle, 3, 0)])) is True
    assert handle_visible(mug, np.concatenate([tiny, np.repeat(handle, 2, 0)])) is False
    assert handle_visible(make_instance("can", 0), body) is None


def test_bounding_box_matches_cv2():
    rng = np.random.default_rng(0)
    for _ in range(20):
        mask = np.zeros((40, 50), np.uint8)
        x, y = rng.integers(0, 40), rng.integers(0, 30)
        mask[y : y + rng.integers(1, 10), x : x + rng.integers(1, 10)] = 1
        assert bounding_box(mask.astype(bool)) == list(cv2.boundingRect(mask))
    assert bounding_box(np.zeros((4, 4), bool)) == [-1, -1, 0, 0]


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_object_coordinates_invert_a_known_pose(dtype):
    K = np.array([[100.0, 0.0, 20.0], [0.0, 110.0, 15.0], [0.0, 0.0, 1.0]])
    rng = np.random.default_rng(1)
    R, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    R *= np.sign(np.linalg.det(R))
    t = np.array([0.1, -0.05, 1.0])
    depth = rng.uniform(0.8, 1.2, size=(30, 40)).astype(dtype)
    mask = np.zeros((30, 40), np.uint8)
    mask[5:20, 10:30] = 1
    coords = object_coordinates(depth, mask, K, R[None], t[None])
    v, u = 7, 12
    camera = depth[v, u] * np.linalg.inv(K) @ [u, v, 1.0]
    np.testing.assert_allclose(coords[v, u], R.T @ (camera - t), atol=1e-6)
    assert np.all(coords[mask == 0] == 0)
    with pytest.raises(ValueError, match="no pose"):
        object_coordinates(depth, mask * 2, K, R[None], t[None])
    with pytest.raises(ValueError, match="depth"):
        object_coordinates(np.zeros_like(depth), mask, K, R[None], t[None])
