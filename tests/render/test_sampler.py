"""Scene layouts: upright tabletop placement, uniform rotations, frustum, determinism, config."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from posenet.assets.model import ObjectModel
from posenet.render.randomization import RandomizationConfig
from posenet.render.sampler import SceneSamplerConfig, _footprint, _rectangles_overlap, sample_scene

K = np.array([[300.0, 0.0, 159.5], [0.0, 300.0, 119.5], [0.0, 0.0, 1.0]])
SIZE = (240, 320)


@pytest.fixture(scope="module")
def models():
    # Off-centre, asymmetric boxes so that a wrong "bottom on the table" or yaw shows.
    out = []
    for k, dims in enumerate([(0.08, 0.12, 0.05), (0.05, 0.2, 0.05), (0.15, 0.04, 0.1)]):
        mesh = trimesh.creation.box(dims)
        mesh.apply_translation([0.01 * k, 0.03, -0.02])
        out.append(ObjectModel(name=f"box{k}", obj_id=k + 1, mesh=mesh))
    return out


def _sample(models, seed, **overrides):
    config = SceneSamplerConfig(**overrides)
    return sample_scene(models, config, RandomizationConfig(), K, SIZE, np.random.default_rng(seed))


def test_tabletop_objects_stand_upright_on_the_table_inside_the_image(models):
    for seed in range(5):
        scene = _sample(models, seed, num_objects=(3, 3), num_distractors=(1, 2))
        normal, offset = scene.table.normal, scene.table.normal @ scene.table.t
        assert len(scene.labelled) >= 2
        for obj in scene.objects:
            np.testing.assert_allclose(obj.R @ [0.0, 1.0, 0.0], normal, atol=1e-9)
            heights = (obj.model.mesh.vertices @ obj.R.T + obj.t) @ normal - offset
            assert abs(heights.min()) < 1e-9  # resting on the plane, not in it
        for obj in scene.labelled:
            centre = obj.R @ obj.model.center + obj.t
            u, v, w = K @ centre
            assert centre[2] > 0 and 0 <= u / w < SIZE[1] and 0 <= v / w < SIZE[0]


def test_tabletop_footprints_do_not_overlap(models):
    for seed in range(5):
        scene = _sample(models, seed, num_objects=(3, 3), object_gap=0.0)
        R_wc, t_wc = scene.table.R, scene.table.t
        points = []
        for obj in scene.objects:
            world = (obj.model.mesh.vertices @ obj.R.T + obj.t - t_wc) @ R_wc  # table frame
            points.append(world[:, [0, 2]])
        for a in range(len(points)):
            for b in range(a + 1, len(points)):
                # Separating axis among the box edges (x-z footprints are rectangles).
                hull_a, hull_b = points[a], points[b]
                separated = False
                for hull in (hull_a, hull_b):
                    for i in range(len(hull)):
                        for j in range(i + 1, len(hull)):
                            edge = hull[j] - hull[i]
                            if np.linalg.norm(edge) < 1e-9:
                                continue
                            axis = np.array([-edge[1], edge[0]]) / np.linalg.norm(edge)
                            pa, pb = hull_a @ axis, hull_b @ axis
                            if pa.max() <= pb.min() + 1e-9 or pb.max() <= pa.min() + 1e-9:
                                separated = True
                assert separated


def test_rectangle_overlap_matches_point_sampling():
    rng = np.random.default_rng(0)
    for _ in range(200):
        rects = []
        for _ in range(2):
            yaw = rng.uniform(0, 2 * np.pi)
            model = ObjectModel("b", 1, trimesh.creation.box(rng.uniform(0.05, 0.3, size=3)))
            rects.append((_footprint(model, yaw, *rng.uniform(-0.2, 0.2, size=2)), yaw))
        (a, _), (b, _) = rects
        grid = np.stack(np.meshgrid(np.linspace(-1, 1, 41), np.linspace(-1, 1, 41)), -1).reshape(
            -1, 2
        )

        def corners(r, grid=grid):
            cx, cz, hx, hz, c, s = r
            local = grid * [hx, hz]
            return np.stack(
                [cx + c * local[:, 0] + s * local[:, 1], cz - s * local[:, 0] + c * local[:, 1]], 1
            )

        def inside(points, r):
            cx, cz, hx, hz, c, s = r
            d = points - [cx, cz]
            lx, lz = c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]
            return (np.abs(lx) <= hx) & (np.abs(lz) <= hz)

        sampled = inside(corners(a), b).any() or inside(corners(b), a).any()
        if sampled:
            assert _rectangles_overlap(a, b, 0.0)


def test_random_layout_rotations_are_uniform(models):
    rotations = []
    for seed in range(60):
        scene = _sample(models, seed, layout="random", num_objects=(3, 3), num_distractors=(0, 0))
        rotations += [o.R for o in scene.objects]
        for obj in scene.objects:
            centre = obj.R @ obj.model.center + obj.t
            assert 0.5 - 1e-9 <= centre[2] <= 1.2 + 1e-9
    angles = Rotation.from_matrix(np.array(rotations)).magnitude()
    # Uniform SO(3): the angle has density (1 - cos a) / pi, mean pi/2 + 2/pi (about 126.5 deg).
    assert abs(np.degrees(angles.mean()) - 126.5) < 8
    assert scene.table is None


def test_same_seed_same_scene_and_other_seed_differs(models):
    a, b, c = _sample(models, 3), _sample(models, 3), _sample(models, 4)
    assert [o.model.name for o in a.objects] == [o.model.name for o in b.objects]
    for x, y in zip(a.objects, b.objects):
        assert np.array_equal(x.R, y.R) and np.array_equal(x.t, y.t)
    assert np.array_equal(a.background, b.background)
    assert not all(np.array_equal(x.t, y.t) for x, y in zip(a.objects, c.objects))


def test_config_errors_name_the_key(models):
    with pytest.raises(ValueError, match="layout"):
        SceneSamplerConfig(layout="floating")
    with pytest.raises(ValueError, match="num_objects"):
        SceneSamplerConfig(num_objects=(3, 2))
    with pytest.raises(ValueError, match="camera_elevation_deg"):
        SceneSamplerConfig(camera_elevation_deg=(0, 90))
    with pytest.raises(ValueError, match="min_visible_fraction"):
        SceneSamplerConfig(min_visible_fraction=1.5)
    with pytest.raises(ValueError, match="models"):
        sample_scene(
            [], SceneSamplerConfig(), RandomizationConfig(), K, SIZE, np.random.default_rng(0)
        )
