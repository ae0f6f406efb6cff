import itertools

import numpy as np
import pytest
import torch
import trimesh
from scipy.optimize import linprog
from scipy.spatial.transform import Rotation

from posenet.assets.procedural import make_instance
from posenet.grasp.collision import (
    CONTACT_TOLERANCE,
    SupportPlane,
    collides_exact,
    collides_fast,
    palm_reach,
    points_between_fingers,
)
from posenet.grasp.grasps import Grasps, grasp_frames
from posenet.grasp.gripper import BOX_NAMES, GRIPPER_PRESETS, ParallelJawGripper
from posenet.grasp.labelling import label_grasps
from posenet.grasp.synthesis import synthesize_grasps
from posenet.grasp.target import GraspTarget

GRIPPER = ParallelJawGripper()


def _random_grasps(target: GraspTarget, count: int, seed: int, spread: float = 0.03):
    rng = np.random.default_rng(seed)
    lo, hi = target.mesh.bounds
    centers = rng.uniform(lo - spread, hi + spread, (count, 3))
    rotations = Rotation.random(count, random_state=seed).as_matrix()
    poses = np.tile(np.eye(4), (count, 1, 1))
    poses[:, :3, :3] = rotations
    poses[:, :3, 3] = centers
    return (
        poses,
        rng.uniform(0.01, GRIPPER.max_width, count),
        rng.choice([0.01, 0.02, 0.03, 0.04], count),
    )


def _penetrating_grasps(target: GraspTarget, count: int, seed: int, min_depth: float = 0.005):
    """Grasps with one box (finger or palm) centred at a point at least ``min_depth`` inside."""
    rng = np.random.default_rng(seed)
    lo, hi = target.mesh.bounds
    candidates = rng.uniform(lo, hi, (6 * count, 3))
    depth = trimesh.proximity.signed_distance(target.mesh, candidates)
    inside = candidates[depth > min_depth][:count]
    assert len(inside) == count
    rotations = Rotation.random(count, random_state=seed + 1).as_matrix()
    widths = rng.uniform(0.02, 0.08, count)
    depths = rng.choice([0.01, 0.03], count)
    boxes = rng.integers(0, 3, count)
    lower, upper = GRIPPER.box_bounds(torch.as_tensor(widths), torch.as_tensor(depths))
    offsets = 0.5 * (lower + upper).numpy()[np.arange(count), boxes]
    poses = np.tile(np.eye(4), (count, 1, 1))
    poses[:, :3, :3] = rotations
    poses[:, :3, 3] = inside - np.einsum("gij,gj->gi", rotations, offsets)
    return poses, widths, depths


def test_a_gripper_placed_through_the_object_collides(box_target):
    # Centred in the 4 x 6 x 3 cm box with a 2 cm opening: the fingers are inside the box.
    poses = grasp_frames(np.zeros((1, 3)), [[0.0, 0.0, -1.0]], [[1.0, 0.0, 0.0]])
    for check in (collides_exact, collides_fast):
        assert check(box_target, poses, [0.02], [0.02], GRIPPER).object.tolist() == [True]


def test_an_open_gripper_around_the_box_is_free(box_target):
    # Opening 6 cm across the 4 cm side, approach along -z from above with fingertips 1 cm below
    # the centre: the palm stays 3.5 cm above the centre, clear of the 1.5 cm half height.
    poses = grasp_frames(np.zeros((1, 3)), [[0.0, 0.0, -1.0]], [[1.0, 0.0, 0.0]])
    for check in (collides_exact, collides_fast):
        assert check(box_target, poses, [0.06], [0.01], GRIPPER).object.tolist() == [False]
    # 4 cm deep, the palm reaches the top face.
    for check in (collides_exact, collides_fast):
        assert check(box_target, poses, [0.06], [0.04], GRIPPER).object.tolist() == [True]


def test_a_box_inside_a_thick_non_convex_object_collides():
    # fcl reports intersecting surfaces only; the inside test must catch a buried gripper.
    ring = GraspTarget(trimesh.creation.annulus(r_min=0.05, r_max=0.25, height=0.2))
    poses = grasp_frames(np.array([[0.15, 0.0, 0.0]]), [[0.0, 0.0, -1.0]], [[0.0, 1.0, 0.0]])
    small = ParallelJawGripper(max_width=0.03, palm_width=0.06, palm_height=0.02)
    for check in (collides_exact, collides_fast):
        assert check(ring, poses, [0.02], [0.01], small).object.tolist() == [True]


def test_fast_check_agrees_with_exact_check():
    mug = GraspTarget(make_instance("mug", 0).mesh)
    sets = [synthesize_grasps(mug, 200, seed=1, plane=None)]
    for target, seed in (
        (mug, 2),
        (GraspTarget(trimesh.creation.box(extents=(0.05, 0.07, 0.04))), 3),
    ):
        poses, widths, depths = _random_grasps(target, 200, seed)
        exact = collides_exact(target, poses, widths, depths, GRIPPER).object
        fast = collides_fast(target, poses, widths, depths, GRIPPER).object
        assert np.mean(exact == fast) >= 0.95
        assert 0.1 < exact.mean() < 0.9
    grasps = sets[0]
    exact = collides_exact(mug, grasps.poses, grasps.widths, grasps.depths, GRIPPER).object
    assert np.mean(exact == grasps.collision_object) >= 0.95


@pytest.mark.parametrize("shape", ["box", "ring", "capsule"])
def test_fast_check_has_no_false_negatives_on_clear_penetrations(shape):
    mesh = {
        "box": trimesh.creation.box(extents=(0.05, 0.07, 0.04)),
        "ring": trimesh.creation.annulus(r_min=0.02, r_max=0.05, height=0.04),
        "capsule": trimesh.creation.capsule(height=0.06, radius=0.025),
    }[shape]
    target = GraspTarget(mesh)
    poses, widths, depths = _penetrating_grasps(target, 40, seed=4)
    assert collides_fast(target, poses, widths, depths, GRIPPER).object.all()
    assert collides_exact(target, poses, widths, depths, GRIPPER).object.all()


def test_plane_checks_agree_with_the_half_space_test(box_target):
    plane = SupportPlane.below(box_target.mesh, up=(0.0, 0.0, 1.0))
    assert plane.offset == pytest.approx(-0.015)
    poses, widths, depths = _random_grasps(box_target, 200, seed=5)
    exact = collides_exact(box_target, poses, widths, depths, GRIPPER, plane=plane).plane
    fast = collides_fast(box_target, poses, widths, depths, GRIPPER, plane=plane).plane
    lower, upper = (
        b.numpy() for b in GRIPPER.box_bounds(torch.as_tensor(widths), torch.as_tensor(depths))
    )
    # Every box shrunk by the contact tolerance: a corner touching the plane is free.
    bounds = np.stack([lower + CONTACT_TOLERANCE, upper - CONTACT_TOLERANCE], axis=-1)
    corners = np.stack(
        [
            np.stack([bounds[..., a, i] for a, i in enumerate(pick)], axis=-1)
            for pick in itertools.product((0, 1), repeat=3)
        ],
        axis=-2,
    ).reshape(len(poses), -1, 3)
    world = np.einsum("gij,gkj->gki", poses[:, :3, :3], corners) + poses[:, None, :3, 3]
    oracle = (world[..., 2] < plane.offset).any(axis=1)
    np.testing.assert_array_equal(fast, oracle)
    np.testing.assert_array_equal(exact, oracle)
    assert oracle.any() and not oracle.all()
    assert not collides_fast(box_target, poses, widths, depths, GRIPPER).plane.any()


def test_points_between_fingers_match_the_closing_region(box_target):
    poses, widths, depths = _random_grasps(box_target, 60, seed=6, spread=0.0)
    for gripper in (GRIPPER, GRIPPER_PRESETS["graspnet"]):
        counts = points_between_fingers(box_target, poses, widths, depths, gripper)
        lower, upper = gripper.closing_region(torch.as_tensor(widths), torch.as_tensor(depths))
        for g in range(len(poses)):
            local = (box_target.points - poses[g, :3, 3]) @ poses[g, :3, :3]
            inside = np.all((local > lower[g].numpy()) & (local < upper[g].numpy()), axis=1)
            assert counts[g] == inside.sum()
        fast = collides_fast(box_target, poses, widths, depths, gripper)
        np.testing.assert_array_equal(fast.points_between, counts)
    assert counts.max() > 10


def test_margin_grows_the_boxes(box_target):
    # Fingers 1 cm clear of the 4 cm side: free without margin, colliding with 1.5 cm of margin.
    poses = grasp_frames(np.zeros((1, 3)), [[0.0, 0.0, -1.0]], [[1.0, 0.0, 0.0]])
    assert not collides_fast(box_target, poses, [0.06], [0.01], GRIPPER).object[0]
    assert collides_fast(box_target, poses, [0.06], [0.01], GRIPPER, margin=0.015).object[0]
    with pytest.raises(ValueError, match="margin"):
        collides_fast(box_target, poses, [0.06], [0.01], GRIPPER, margin=-1.0)


def test_support_plane_frames_and_validation():
    plane = SupportPlane.from_point_normal([0.0, -0.1, 0.0], [0.0, 2.0, 0.0])
    assert plane.normal == (0.0, 1.0, 0.0) and plane.offset == pytest.approx(-0.1)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("x", 90, degrees=True).as_matrix()
    T[:3, 3] = [0.0, 0.0, 0.5]
    moved = plane.transformed(T)
    point = np.array([0.3, -0.1, 0.2])
    moved_point = T[:3, :3] @ point + T[:3, 3]
    assert moved.signed_distance(moved_point) == pytest.approx(plane.signed_distance(point))
    back = moved.transformed(np.linalg.inv(T))
    np.testing.assert_allclose(back.normal, plane.normal, atol=1e-12)
    with pytest.raises(ValueError, match="normal: expected a non-zero"):
        SupportPlane((0.0, 0.0, 0.0), 0.0)
    with pytest.raises(ValueError, match="points: expected at least one point"):
        SupportPlane.below(np.zeros((0, 3)))


def test_bad_grasp_arrays(box_target):
    poses = grasp_frames(np.zeros((2, 3)), [[0.0, 0.0, -1.0]] * 2, [[1.0, 0.0, 0.0]] * 2)
    with pytest.raises(ValueError, match=r"widths: expected shape \(2,\)"):
        collides_fast(box_target, poses, [0.05], [0.01, 0.01], GRIPPER)
    with pytest.raises(ValueError, match="depths: contains NaN"):
        collides_exact(box_target, poses, [0.05, 0.05], [0.01, np.nan], GRIPPER)
    assert BOX_NAMES == ("left_finger", "right_finger", "palm")


def test_fingers_closed_onto_the_contacts_touch_but_do_not_collide(box_mesh, box_target):
    # Centred across the 4 cm side of the 4 x 6 x 3 cm box, approaching along its 3 cm axis,
    # 1 cm deep, opened exactly to the contact distance: the inner faces lie on the faces x = +-2
    # cm and the palm (6 cm high along y) rests on the support plane y = -3 cm. Touching is
    # contact, not collision; closing 1 mm further pushes each finger 0.5 mm into the box.
    poses = grasp_frames(np.zeros((1, 3)), [[0.0, 0.0, -1.0]], [[1.0, 0.0, 0.0]])
    plane = SupportPlane.below(box_mesh, up=(0.0, 1.0, 0.0))
    for check in (collides_exact, collides_fast):
        touching = check(box_target, poses, [0.04], [0.01], GRIPPER, plane=plane)
        assert touching.object.tolist() == [False] and touching.plane.tolist() == [False]
        assert check(box_target, poses, [0.039], [0.01], GRIPPER).object.tolist() == [True]
    labelled = label_grasps(
        box_target, Grasps(poses, [0.04], [0.01]), GRIPPER, plane=plane, collision="exact"
    )
    assert labelled.mu_min.tolist() == [0.0]
    assert labelled.success([0.2]).tolist() == [[True]]


def test_palm_reach_matches_a_linear_program_on_the_box(box_mesh, box_target):
    # The box's reach behind the closing line under the palm is the largest -x over the box cut
    # to the palm's footprint (|y| <= palm_width / 2, |z| <= palm_height / 2): a linear program
    # over the polytope. The dense sample (3 mm spacing) can only fall short of it, by less than
    # a few sample spacings.
    poses, widths, _ = _random_grasps(box_target, 40, seed=8, spread=0.0)
    reach = palm_reach(box_target, poses, widths, GRIPPER)
    half = 0.5 * box_mesh.extents
    for g in range(len(poses)):
        R, t = poses[g, :3, :3], poses[g, :3, 3]
        # Variables: the point p in the object frame; local = R^T (p - t).
        rows = np.concatenate([R[:, 1:].T, -R[:, 1:].T])
        bounds_local = np.array([0.5 * GRIPPER.palm_width, 0.5 * GRIPPER.palm_height] * 2)
        result = linprog(
            c=R[:, 0],
            A_ub=rows,
            b_ub=bounds_local + rows @ t,
            bounds=list(zip(-half, half)),
        )
        assert result.status == 0
        expected = -(R[:, 0] @ (result.x - t))
        assert reach[g] <= expected + 1e-6
        assert reach[g] >= expected - 0.01
    assert np.ptp(reach) > 0.02
