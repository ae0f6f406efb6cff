"""Tests of posenet.metrics.pose against scipy, brute force and hand-computed cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from posenet.geometry.symmetry import Symmetry, stack_symmetries
from posenet.metrics.pose import (
    add,
    add_s,
    add_s_auc,
    add_s_recall,
    adds,
    rotation_error,
    symmetric_rotation_error,
    translation_error,
    within,
)

DTYPES = [torch.float32, torch.float64]
# Angles of float32 rotations are good to about 1e-3 degree after the matrix products involved.
ATOL = {torch.float32: 3e-5, torch.float64: 1e-10}


def random_rotations(n: int, seed: int) -> np.ndarray:
    return Rotation.random(n, random_state=seed).as_matrix()


def y_rotation(angle: float) -> np.ndarray:
    return Rotation.from_euler("y", angle).as_matrix()


def brute_force_symmetric_error(R_est: np.ndarray, R_gt: np.ndarray, sym: Symmetry) -> np.ndarray:
    """min over a fine discretisation of the symmetry of scipy's rotation magnitude."""
    S = sym.transforms(continuous_steps=3600)[:, :3, :3]
    errors = []
    for Re, Rg in zip(R_est, R_gt):
        cands = Rg[None] @ S
        errors.append(Rotation.from_matrix(np.swapaxes(cands, -1, -2) @ Re).magnitude().min())
    return np.array(errors)


@pytest.mark.parametrize("dtype", DTYPES)
def test_rotation_error_matches_scipy_magnitude(dtype):
    R_est, R_gt = random_rotations(500, 0), random_rotations(500, 1)
    expected = Rotation.from_matrix(R_est @ np.swapaxes(R_gt, -1, -2)).magnitude()
    got = rotation_error(torch.tensor(R_est, dtype=dtype), torch.tensor(R_gt, dtype=dtype))
    assert got.dtype == dtype and got.shape == (500,)
    np.testing.assert_allclose(got.numpy(), expected, atol=ATOL[dtype] * 10)


def test_rotation_error_batched_shapes_broadcast():
    R_est = torch.tensor(random_rotations(12, 2)).reshape(3, 4, 3, 3)
    R_gt = torch.tensor(random_rotations(4, 3))
    got = rotation_error(R_est, R_gt)
    assert got.shape == (3, 4)
    expected = Rotation.from_matrix(
        R_est.reshape(-1, 3, 3).numpy() @ np.swapaxes(np.tile(R_gt.numpy(), (3, 1, 1)), -1, -2)
    ).magnitude()
    np.testing.assert_allclose(got.reshape(-1).numpy(), expected, atol=1e-10)


def test_rotation_error_stable_near_zero_and_pi():
    R = torch.tensor(random_rotations(1, 4)[0])
    tiny = torch.tensor(Rotation.from_rotvec([1e-7, 0, 0]).as_matrix())
    assert float(rotation_error(R @ tiny, R)) == pytest.approx(1e-7, rel=1e-5)
    assert float(rotation_error(R, R)) == 0.0
    near_pi = torch.tensor(Rotation.from_rotvec([0, math.pi - 1e-7, 0]).as_matrix())
    assert float(rotation_error(R @ near_pi, R)) == pytest.approx(math.pi - 1e-7, abs=1e-9)
    # Float32 identical rotations: an unclipped arccos gives NaN here (NOCS defect 3).
    R32 = R.float()
    assert float(rotation_error(R32, R32)) < 1e-3


@pytest.mark.parametrize("dtype", DTYPES)
def test_continuous_symmetry_rotated_about_axis_has_zero_error(dtype):
    sym = Symmetry.about_axis((0.0, 1.0, 0.0))
    R_gt = random_rotations(50, 5)
    angles = np.random.default_rng(0).uniform(-math.pi, math.pi, 50)
    R_est = R_gt @ np.stack([y_rotation(a) for a in angles])
    got = rotation_error(torch.tensor(R_est, dtype=dtype), torch.tensor(R_gt, dtype=dtype), sym)
    assert float(got.max()) < (3e-3 if dtype == torch.float32 else 1e-7)
    # Without the symmetry the same poses are far apart.
    assert float(rotation_error(torch.tensor(R_est), torch.tensor(R_gt)).median()) > 0.5


def test_continuous_symmetry_is_angle_between_axes_and_brute_force_minimum():
    sym = Symmetry.about_axis((0.0, 1.0, 0.0))
    R_est, R_gt = random_rotations(20, 6), random_rotations(20, 7)
    got = rotation_error(torch.tensor(R_est), torch.tensor(R_gt), sym).numpy()
    cosines = np.clip(np.einsum("bi,bi->b", R_est[:, :, 1], R_gt[:, :, 1]), -1.0, 1.0)
    np.testing.assert_allclose(got, np.arccos(cosines), atol=1e-7)
    brute = brute_force_symmetric_error(R_est, R_gt, sym)
    # The brute-force grid has a 0.1 degree step; the closed form is the infimum below it.
    assert np.all(got <= brute + 1e-9)
    np.testing.assert_allclose(got, brute, atol=1e-3)


def test_discrete_symmetry_matches_brute_force_and_is_zero_on_equivalents():
    flip_z = np.eye(4)
    flip_z[:3, :3] = Rotation.from_euler("z", math.pi).as_matrix()
    sym = Symmetry(discrete=flip_z[None])
    R_gt = random_rotations(30, 8)
    R_est = random_rotations(30, 9)
    got = rotation_error(torch.tensor(R_est), torch.tensor(R_gt), sym).numpy()
    np.testing.assert_allclose(got, brute_force_symmetric_error(R_est, R_gt, sym), atol=1e-9)
    equivalent = R_gt @ flip_z[:3, :3]
    zero = rotation_error(torch.tensor(equivalent), torch.tensor(R_gt), sym)
    assert float(zero.max()) < 1e-7
    assert float(rotation_error(torch.tensor(equivalent), torch.tensor(R_gt)).min()) > 3.14


def test_continuous_with_discrete_flip_matches_brute_force():
    # A closed cylinder: continuous about y plus the half turn about x that swaps its ends.
    flip_x = np.eye(4)
    flip_x[:3, :3] = Rotation.from_euler("x", math.pi).as_matrix()
    sym = Symmetry.about_axis((0.0, 1.0, 0.0), discrete=flip_x[None])
    R_est, R_gt = random_rotations(15, 10), random_rotations(15, 11)
    got = rotation_error(torch.tensor(R_est), torch.tensor(R_gt), sym).numpy()
    np.testing.assert_allclose(got, brute_force_symmetric_error(R_est, R_gt, sym), atol=1e-3)
    assert np.all(got <= math.pi / 2 + 1e-9)  # the flip folds the axis error into [0, 90] deg


def test_symmetric_rotation_error_with_per_element_symmetries():
    syms = [Symmetry.none(), Symmetry.about_axis((0.0, 0.0, 1.0)), Symmetry.none()]
    axis, rotations = stack_symmetries(syms, dtype=torch.float64)
    R_est, R_gt = random_rotations(3, 12), random_rotations(3, 13)
    got = symmetric_rotation_error(torch.tensor(R_est), torch.tensor(R_gt), axis, rotations)
    for k, sym in enumerate(syms):
        one = rotation_error(torch.tensor(R_est[k]), torch.tensor(R_gt[k]), sym)
        assert float(got[k]) == pytest.approx(float(one), abs=1e-12)


def test_failed_estimate_has_infinite_error():
    R_gt = torch.tensor(random_rotations(3, 14))
    R_est = R_gt.clone()
    R_est[1, 0, 0] = float("nan")
    err = rotation_error(R_est, R_gt, Symmetry.about_axis())
    assert err[1] == math.inf and torch.isfinite(err[[0, 2]]).all()
    t = torch.zeros(3, 3, dtype=torch.float64)
    t_est = t.clone()
    t_est[2, 1] = float("inf")
    assert translation_error(t_est, t).tolist() == [0.0, 0.0, math.inf]
    points = torch.rand(20, 3, dtype=torch.float64)
    assert add(R_est, t, R_gt, t, points)[1] == math.inf
    assert adds(R_est, t, R_gt, t, points)[1] == math.inf


@pytest.mark.parametrize("dtype", DTYPES)
def test_translation_error_is_euclidean_distance(dtype):
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(2, 5, 4, 3))
    got = translation_error(torch.tensor(a, dtype=dtype), torch.tensor(b, dtype=dtype))
    assert got.shape == (5, 4) and got.dtype == dtype
    np.testing.assert_allclose(got.numpy(), np.linalg.norm(a - b, axis=-1), rtol=1e-6)


@pytest.mark.parametrize("dtype", DTYPES)
def test_add_of_pure_translation_offset_is_offset_norm(dtype):
    points = torch.randn(100, 3, generator=torch.Generator().manual_seed(0), dtype=dtype)
    R = torch.tensor(random_rotations(1, 15)[0], dtype=dtype)
    t_gt = torch.tensor([0.1, -0.2, 0.8], dtype=dtype)
    offset = torch.tensor([0.03, 0.0, -0.04], dtype=dtype)
    got = add(R, t_gt + offset, R, t_gt, points)
    assert float(got) == pytest.approx(0.05, rel=1e-6)


@pytest.mark.parametrize("dtype", DTYPES)
def test_add_and_adds_match_numpy_and_kdtree_oracles(dtype):
    rng = np.random.default_rng(2)
    points = rng.normal(scale=0.05, size=(300, 3))
    R_est, R_gt = random_rotations(6, 16), random_rotations(6, 17)
    t_est, t_gt = rng.normal(scale=0.02, size=(2, 6, 3)) + [0, 0, 0.6]
    T = lambda x: torch.tensor(x, dtype=dtype)  # noqa: E731
    got_add = add(T(R_est), T(t_est), T(R_gt), T(t_gt), T(points)).numpy()
    got_adds = adds(T(R_est), T(t_est), T(R_gt), T(t_gt), T(points)).numpy()
    tol = 1e-5 if dtype == torch.float32 else 1e-12
    for k in range(6):
        est = points @ R_est[k].T + t_est[k]
        gt = points @ R_gt[k].T + t_gt[k]
        assert got_add[k] == pytest.approx(np.linalg.norm(est - gt, axis=1).mean(), abs=tol)
        nearest, _ = cKDTree(est).query(gt)
        assert got_adds[k] == pytest.approx(nearest.mean(), abs=tol)


def test_adds_chunked_search_equals_single_chunk(monkeypatch):
    import posenet.metrics.pose as pose_module

    rng = np.random.default_rng(3)
    points = torch.tensor(rng.normal(size=(257, 3)))
    R_est, R_gt = torch.tensor(random_rotations(2, 18)), torch.tensor(random_rotations(2, 19))
    t = torch.zeros(2, 3, dtype=torch.float64)
    full = adds(R_est, t, R_gt, t, points)
    monkeypatch.setattr(pose_module, "_MAX_PAIRWISE", 1000)
    assert torch.equal(adds(R_est, t, R_gt, t, points), full)


def test_adds_of_cylinder_rotated_about_its_axis_is_near_zero():
    # 360 angles x 8 heights on a cylinder of radius 5 cm; a rotation by a non-grid angle moves a
    # point at most half a step from a sample: chord 2 r sin(pi / (2 * 360)) = 4.4e-4 m.
    radius, n = 0.05, 360
    theta = np.linspace(0, 2 * math.pi, n, endpoint=False)
    heights = np.linspace(-0.05, 0.05, 8)
    th, h = np.meshgrid(theta, heights)
    points = torch.tensor(
        np.stack([radius * np.cos(th), h, radius * np.sin(th)], -1).reshape(-1, 3)
    )
    R_gt = torch.tensor(random_rotations(1, 20)[0])
    R_est = R_gt @ torch.tensor(y_rotation(0.7314))
    t = torch.tensor([0.0, 0.0, 0.7], dtype=torch.float64)
    bound = 2 * radius * math.sin(math.pi / (2 * n))
    assert float(adds(R_est, t, R_gt, t, points)) < bound
    assert float(add(R_est, t, R_gt, t, points)) > 0.03
    assert float(add_s(R_est, t, R_gt, t, points, Symmetry.about_axis())) < bound
    assert float(add_s(R_est, t, R_gt, t, points, Symmetry.none())) > 0.03


@pytest.mark.parametrize("dtype", DTYPES)
def test_cube_rotated_90_about_z_add_vs_adds_on_vertices(dtype):
    a = 0.05
    vertices = torch.tensor(
        [[x, y, z] for x in (-a, a) for y in (-a, a) for z in (-a, a)], dtype=dtype
    )
    R_gt = torch.eye(3, dtype=dtype)
    R_est = torch.tensor(Rotation.from_euler("z", 90, degrees=True).as_matrix(), dtype=dtype)
    t = torch.tensor([0.0, 0.0, 0.5], dtype=dtype)
    # Every vertex (x, y) moves to (-y, x): a distance of sqrt(2 (x^2 + y^2)) = 2a.
    assert float(add(R_est, t, R_gt, t, vertices)) == pytest.approx(2 * a, rel=1e-6)
    assert float(adds(R_est, t, R_gt, t, vertices)) == pytest.approx(0.0, abs=1e-7)


def test_add_s_with_per_element_mask():
    points = torch.randn(50, 3, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    R_est, R_gt = torch.tensor(random_rotations(2, 21)), torch.tensor(random_rotations(2, 22))
    t = torch.zeros(2, 3, dtype=torch.float64)
    got = add_s(R_est, t, R_gt, t, points, torch.tensor([True, False]))
    assert float(got[0]) == float(adds(R_est, t, R_gt, t, points)[0])
    assert float(got[1]) == float(add(R_est, t, R_gt, t, points)[1])
    with pytest.raises(ValueError, match="symmetry"):
        add_s(R_est, t, R_gt, t, points, "yes")


def test_add_and_adds_gradcheck():
    gen = torch.Generator().manual_seed(2)
    points = torch.randn(12, 3, generator=gen, dtype=torch.float64)
    R_gt = torch.tensor(random_rotations(1, 23)[0])
    R_est = torch.tensor(random_rotations(1, 24)[0], requires_grad=True)
    t_est = torch.randn(3, generator=gen, dtype=torch.float64, requires_grad=True)
    t_gt = torch.zeros(3, dtype=torch.float64)
    assert torch.autograd.gradcheck(lambda R, t: add(R, t, R_gt, t_gt, points), (R_est, t_est))
    assert torch.autograd.gradcheck(lambda R, t: adds(R, t, R_gt, t_gt, points), (R_est, t_est))


def test_axis_error_gradcheck():
    R_gt = torch.tensor(random_rotations(1, 25)[0])
    R_est = torch.tensor(random_rotations(1, 26)[0], requires_grad=True)
    sym = Symmetry.about_axis((0.0, 1.0, 0.0))
    assert torch.autograd.gradcheck(lambda R: rotation_error(R, R_gt, sym), (R_est,))


def test_within_is_strict_and_converts_units():
    re = torch.tensor(
        [math.radians(4.99), math.radians(5.0), math.radians(1.0), float("nan")],
        dtype=torch.float64,
    )
    te = torch.tensor([0.0499, 0.01, 0.05, 0.0], dtype=torch.float64)
    assert within(re, te, 5.0, 5.0).tolist() == [True, False, False, False]
    assert within(re, te, 10.0, 10.0).tolist() == [True, True, True, False]
    with pytest.raises(ValueError, match="degrees"):
        within(re, te, -1.0, 5.0)


def test_add_s_recall_counts_failures_as_misses():
    errors = torch.tensor([0.001, 0.009, 0.011, math.inf, float("nan")], dtype=torch.float64)
    assert float(add_s_recall(errors, 0.1)) == pytest.approx(2 / 5)
    diameters = torch.tensor([0.02, 0.2, 0.2, 0.2, 0.2], dtype=torch.float64)
    assert float(add_s_recall(errors, diameters)) == pytest.approx(3 / 5)
    with pytest.raises(ValueError, match="diameters"):
        add_s_recall(errors, 0.0)


def test_add_s_auc_hand_computed_and_against_numerical_integration():
    errors = torch.tensor([0.0, 0.05, 0.2, math.inf], dtype=torch.float64)
    # Areas under the four step functions, normalised by 0.1 m: 1, 0.5, 0 and 0.
    assert float(add_s_auc(errors)) == pytest.approx(0.375, abs=1e-12)
    rng = np.random.default_rng(4)
    e = rng.uniform(0.0, 0.15, 200)
    grid = np.linspace(0.0, 0.1, 200001)
    accuracy = (e[None, :] < grid[:, None]).mean(1)
    integral = np.trapezoid(accuracy, grid) / 0.1
    assert float(add_s_auc(torch.tensor(e))) == pytest.approx(integral, abs=1e-4)
    assert float(add_s_auc(torch.zeros(3))) == 1.0


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: rotation_error(torch.eye(3), torch.eye(4)), "R_gt"),
        (lambda: rotation_error(torch.eye(3), torch.full((3, 3), float("nan"))), "R_gt"),
        (lambda: rotation_error(torch.eye(3), torch.eye(3), "y"), "symmetry"),
        (lambda: translation_error(torch.zeros(2), torch.zeros(3)), "t_est"),
        (
            lambda: add(
                torch.eye(3), torch.zeros(3), torch.eye(3), torch.zeros(3), torch.zeros(0, 3)
            ),
            "points",
        ),
        (
            lambda: adds(
                torch.eye(3), torch.zeros(3), torch.eye(3), torch.zeros(3), torch.zeros(4, 2)
            ),
            "points",
        ),
        (lambda: add_s_auc(torch.zeros(0)), "errors"),
        (lambda: add_s_auc(torch.zeros(2), max_threshold=0.0), "max_threshold"),
    ],
)
def test_bad_input_raises_value_error_naming_argument(call, match):
    with pytest.raises(ValueError, match=match):
        call()
