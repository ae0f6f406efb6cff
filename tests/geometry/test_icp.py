"""ICP: the torch backend against open3d's registration, analytic cases and bad inputs."""

from __future__ import annotations

import functools

import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from posenet.geometry.icp import ICP_METHODS, IcpResult, estimate_normals, icp

open3d = pytest.importorskip("open3d")


@pytest.fixture(autouse=True, scope="module")
def _one_torch_thread():
    """Two test workers share two cores: more torch threads only wait on each other."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@functools.cache
def _mesh() -> trimesh.Trimesh:
    """A bracket-like object without symmetries: a plate, a post and an off-centre block."""
    plate = trimesh.creation.box((0.10, 0.06, 0.02))
    post = trimesh.creation.cylinder(radius=0.012, height=0.07, sections=24)
    post.apply_translation((0.03, 0.015, 0.035))
    block = trimesh.creation.box((0.03, 0.025, 0.04))
    block.apply_translation((-0.035, -0.02, 0.03))
    return trimesh.util.concatenate([plate, post, block])


def _samples(count: int, seed: int) -> np.ndarray:
    return trimesh.sample.sample_surface(_mesh(), count, seed=seed)[0]


def _rigid(rotvec, translation) -> np.ndarray:
    transform = np.eye(4)
    transform[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    transform[:3, 3] = translation
    return transform


def _perturbation(seed: int, degrees: float = 10.0, metres: float = 0.02) -> np.ndarray:
    """A rigid transform of exactly ``degrees`` and ``metres`` in random directions."""
    rng = np.random.default_rng(seed)
    axis, direction = rng.normal(size=(2, 3))
    axis /= np.linalg.norm(axis)
    direction /= np.linalg.norm(direction)
    return _rigid(np.deg2rad(degrees) * axis, metres * direction)


def _apply(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ transform[:3, :3].T + transform[:3, 3]


@functools.cache
def _problem(count: int = 1500, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Independent surface samples of the mesh: source, target, and the transform between them."""
    truth = _perturbation(seed)
    target = _samples(count, seed=100 + seed)
    source = _apply(np.linalg.inv(truth), _samples(count, seed=200 + seed))
    return source, target, truth


def _pose_errors(estimate: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """Rotation error in degrees and translation error in metres."""
    relative = estimate[:3, :3] @ truth[:3, :3].T
    degrees = float(np.rad2deg(Rotation.from_matrix(relative).magnitude()))
    return degrees, float(np.linalg.norm(estimate[:3, 3] - truth[:3, 3]))


@pytest.mark.parametrize("method", ICP_METHODS)
def test_backends_agree(method):
    source, target, _ = _problem()
    torch_result = icp(torch.from_numpy(source), torch.from_numpy(target), method=method)
    open3d_result = icp(
        torch.from_numpy(source), torch.from_numpy(target), method=method, backend="open3d"
    )
    assert abs(float(torch_result.rmse) - float(open3d_result.rmse)) < 1e-4
    assert abs(float(torch_result.fitness) - float(open3d_result.fitness)) < 1e-3
    torch.testing.assert_close(torch_result.transform, open3d_result.transform, atol=1e-4, rtol=0)
    assert bool(torch_result.converged) and bool(open3d_result.converged)


@pytest.mark.parametrize("backend", ["torch", "open3d"])
@pytest.mark.parametrize("method", ICP_METHODS)
def test_converges_from_10_degrees_2_centimetres(method, backend):
    source, target, truth = _problem()
    start = _pose_errors(np.eye(4), truth)
    assert start == pytest.approx((10.0, 0.02))
    result = icp(torch.from_numpy(source), torch.from_numpy(target), method=method, backend=backend)
    degrees, metres = _pose_errors(result.transform.numpy(), truth)
    assert degrees < 1.0 and metres < 0.002
    assert bool(result.converged) and 0 < int(result.iterations) < 30
    assert float(result.fitness) > 0.99
    # Independent samples of a surface do not coincide: compare with the rmse at the truth.
    distance, _ = cKDTree(target).query(_apply(truth, source))
    assert float(result.rmse) < 1.02 * np.sqrt(np.mean(distance**2))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("method", ICP_METHODS)
def test_exact_correspondences_recover_the_transform(method, dtype):
    target = _samples(400, seed=7)
    truth = _perturbation(seed=3, degrees=5.0, metres=0.01)
    source = _apply(np.linalg.inv(truth), target)
    result = icp(
        torch.from_numpy(source).to(dtype),
        torch.from_numpy(target).to(dtype),
        method=method,
        max_iterations=100,
        tolerance=1e-13 if dtype == torch.float64 else 1e-8,
    )
    assert bool(result.converged)
    assert result.transform.dtype == result.rmse.dtype == dtype
    atol = 1e-9 if dtype == torch.float64 else 1e-5
    np.testing.assert_allclose(result.transform.double().numpy(), truth, atol=atol)
    assert float(result.rmse) < (1e-9 if dtype == torch.float64 else 1e-5)
    assert float(result.fitness) == 1.0


def test_translation_convention_maps_source_onto_target():
    target = torch.from_numpy(_samples(600, seed=4))
    offset = torch.tensor([0.004, -0.002, 0.001], dtype=torch.float64)
    result = icp(target - offset, target, tolerance=1e-13, max_iterations=100)
    assert bool(result.converged)
    expected = torch.eye(4, dtype=torch.float64)
    expected[:3, 3] = offset
    torch.testing.assert_close(result.transform, expected, atol=1e-9, rtol=0)


def test_metrics_at_init_match_open3d_and_brute_force():
    source, target, _ = _problem()
    init = _perturbation(seed=9, degrees=3.0, metres=0.005)
    result = icp(
        torch.from_numpy(source),
        torch.from_numpy(target),
        init=torch.from_numpy(init),
        max_iterations=0,
        max_correspondence_distance=0.004,
    )
    distance = np.linalg.norm(_apply(init, source)[:, None, :] - target[None, :, :], axis=-1).min(
        -1
    )
    kept = distance < 0.004
    assert float(result.fitness) == pytest.approx(kept.mean(), abs=1e-12)
    assert float(result.rmse) == pytest.approx(np.sqrt(np.mean(distance[kept] ** 2)), abs=1e-12)
    evaluation = open3d.pipelines.registration.evaluate_registration(
        open3d.geometry.PointCloud(open3d.utility.Vector3dVector(source)),
        open3d.geometry.PointCloud(open3d.utility.Vector3dVector(target)),
        0.004,
        init,
    )
    assert float(result.fitness) == pytest.approx(evaluation.fitness, abs=1e-12)
    assert float(result.rmse) == pytest.approx(evaluation.inlier_rmse, abs=1e-12)
    assert int(result.iterations) == 0 and not bool(result.converged)
    np.testing.assert_array_equal(result.transform.numpy(), init)


def test_rejected_pairs_lower_fitness_not_rmse():
    target = _samples(1000, seed=5)
    source = target.copy()
    source[:300] += (0.0, 0.0, 1.0)
    result = icp(torch.from_numpy(source), torch.from_numpy(target))
    assert float(result.fitness) == pytest.approx(0.7, abs=1e-12)
    assert float(result.rmse) < 1e-12
    np.testing.assert_allclose(result.transform.numpy(), np.eye(4), atol=1e-12)
    assert int(result.iterations) == 1 and bool(result.converged)


@pytest.mark.parametrize("backend", ["torch", "open3d"])
def test_no_pairs_within_reach_reports_failure(backend):
    target = torch.from_numpy(_samples(300, seed=6))
    init = torch.eye(4, dtype=torch.float64)
    init[0, 3] = 1.0
    result = icp(target, target, init=init, backend=backend)
    assert float(result.fitness) == 0.0 and float(result.rmse) == 0.0
    assert int(result.iterations) == 0 and not bool(result.converged)
    torch.testing.assert_close(result.transform, init)


@pytest.mark.parametrize("method", ICP_METHODS)
def test_batch_of_different_sizes_equals_single_runs(method):
    sizes = (700, 400, 1000)
    sources, targets, inits = [], [], []
    for i, size in enumerate(sizes):
        truth = _perturbation(seed=20 + i, degrees=6.0, metres=0.01)
        targets.append(torch.from_numpy(_samples(size + 50 * i, seed=30 + i)))
        sources.append(torch.from_numpy(_apply(np.linalg.inv(truth), _samples(size, seed=40 + i))))
        inits.append(torch.from_numpy(_perturbation(seed=50 + i, degrees=1.0, metres=0.002)))
    batched = icp(sources, targets, init=torch.stack(inits), method=method)
    assert batched.transform.shape == (3, 4, 4) and batched.iterations.shape == (3,)
    for i in range(3):
        single = icp(sources[i], targets[i], init=inits[i], method=method)
        torch.testing.assert_close(batched.transform[i], single.transform, atol=1e-10, rtol=0)
        assert float(batched.rmse[i]) == pytest.approx(float(single.rmse), abs=1e-12)
        assert float(batched.fitness[i]) == float(single.fitness)
        assert int(batched.iterations[i]) == int(single.iterations)


def test_padding_with_mask_ignores_padded_values():
    source, target, truth = _problem()
    padded_source = torch.full((1, len(source) + 40, 3), float("nan"), dtype=torch.float64)
    padded_source[0, : len(source)] = torch.from_numpy(source)
    mask = torch.zeros(1, len(source) + 40, dtype=torch.bool)
    mask[0, : len(source)] = True
    masked = icp(padded_source, torch.from_numpy(target)[None], source_mask=mask)
    plain = icp(torch.from_numpy(source), torch.from_numpy(target))
    torch.testing.assert_close(masked.transform[0], plain.transform, atol=1e-12, rtol=0)
    assert float(masked.fitness[0]) == float(plain.fitness)


def test_leading_dimensions_broadcast():
    source, target, _ = _problem(count=500)
    inits = torch.stack(
        [torch.from_numpy(_perturbation(seed=60 + i, degrees=2.0, metres=0.003)) for i in range(6)]
    ).reshape(2, 3, 4, 4)
    result = icp(torch.from_numpy(source), torch.from_numpy(target), init=inits)
    assert isinstance(result, IcpResult)
    assert result.transform.shape == (2, 3, 4, 4)
    assert result.rmse.shape == result.fitness.shape == result.converged.shape == (2, 3)
    single = icp(torch.from_numpy(source), torch.from_numpy(target), init=inits[1, 2])
    torch.testing.assert_close(result.transform[1, 2], single.transform, atol=1e-10, rtol=0)
    assert int(result.iterations[1, 2]) == int(single.iterations)


@pytest.mark.parametrize("method", ICP_METHODS)
def test_brute_force_search_equals_kdtree(method):
    source, target, _ = _problem(count=800)
    kwargs = dict(method=method, neighbor_search="brute_force", chunk_elements=200_000)
    brute = icp(torch.from_numpy(source), torch.from_numpy(target), **kwargs)
    kdtree = icp(torch.from_numpy(source), torch.from_numpy(target), method=method)
    torch.testing.assert_close(brute.transform, kdtree.transform, atol=1e-10, rtol=0)
    assert int(brute.iterations) == int(kdtree.iterations)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("method", ICP_METHODS)
def test_cuda_matches_cpu(method):
    source, target, _ = _problem()
    cpu = icp(torch.from_numpy(source), torch.from_numpy(target), method=method)
    cuda = icp(torch.from_numpy(source).cuda(), torch.from_numpy(target).cuda(), method=method)
    assert cuda.transform.device.type == "cuda"
    torch.testing.assert_close(cuda.transform.cpu(), cpu.transform, atol=1e-8, rtol=0)


@pytest.mark.parametrize("method", ["point_to_point", "point_to_plane"])
def test_float32_matches_float64(method):
    # point_to_plane builds its per-pair rows in the dtype of the points, sums them in float64.
    source, target, _ = _problem()
    single = icp(torch.from_numpy(source).float(), torch.from_numpy(target).float(), method=method)
    double = icp(torch.from_numpy(source), torch.from_numpy(target), method=method)
    assert single.transform.dtype == torch.float32
    torch.testing.assert_close(single.transform.double(), double.transform, atol=1e-5, rtol=0)


def test_given_normals_are_used():
    source, target, _ = _problem(count=800)
    normals = estimate_normals(torch.from_numpy(target))
    given = icp(
        torch.from_numpy(source),
        torch.from_numpy(target),
        method="point_to_plane",
        target_normals=-3.0 * normals,
    )
    estimated = icp(torch.from_numpy(source), torch.from_numpy(target), method="point_to_plane")
    torch.testing.assert_close(given.transform, estimated.transform, atol=1e-12, rtol=0)
    random_normals = torch.randn(len(target), 3, generator=torch.Generator().manual_seed(0))
    wrong = icp(
        torch.from_numpy(source),
        torch.from_numpy(target),
        method="point_to_plane",
        target_normals=random_normals.double(),
    )
    assert not torch.allclose(wrong.transform, estimated.transform, atol=1e-4)


def test_point_to_plane_on_a_rotationally_symmetric_object():
    # A cylinder does not constrain the rotation about its axis: the update must not spin it.
    can = trimesh.creation.cylinder(radius=0.03, height=0.1, sections=64)
    target = trimesh.sample.sample_surface(can, 1500, seed=0)[0]
    truth = _rigid(np.deg2rad(4.0) * np.array([1.0, 0.0, 0.0]), (0.004, 0.0, -0.003))
    source = _apply(np.linalg.inv(truth), trimesh.sample.sample_surface(can, 1500, seed=1)[0])
    result = icp(torch.from_numpy(source), torch.from_numpy(target), method="point_to_plane")
    estimate = result.transform.numpy()
    axis = estimate[:3, :3] @ np.array([0.0, 0.0, 1.0])
    expected_axis = truth[:3, :3] @ np.array([0.0, 0.0, 1.0])
    assert np.degrees(np.arccos(np.clip(axis @ expected_axis, -1.0, 1.0))) < 0.5
    assert np.linalg.norm(estimate[:3, 3] - truth[:3, 3]) < 0.001
    assert _pose_errors(estimate, truth)[0] < 5.0


def test_estimate_normals_on_a_sphere_are_radial():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    points = trimesh.sample.sample_surface(sphere, 2000, seed=0)[0]
    for dtype in (torch.float32, torch.float64):
        normals = estimate_normals(torch.from_numpy(points).to(dtype)).double().numpy()
        radial = points / np.linalg.norm(points, axis=-1, keepdims=True)
        np.testing.assert_allclose(np.linalg.norm(normals, axis=-1), 1.0, atol=1e-6)
        assert np.abs(np.sum(normals * radial, axis=-1)).min() > 0.99


def test_estimate_normals_match_open3d():
    points = _samples(2000, seed=8)
    cloud = open3d.geometry.PointCloud(open3d.utility.Vector3dVector(points))
    cloud.estimate_normals(open3d.geometry.KDTreeSearchParamKNN(20))
    expected = np.asarray(cloud.normals)
    normals = estimate_normals(torch.from_numpy(points), k=20).numpy()
    agreement = np.abs(np.sum(normals * expected, axis=-1))
    # Points on an edge have two nearly equal small eigenvalues; everywhere else they agree.
    assert np.mean(agreement > 0.999) > 0.98


def test_estimate_normals_batched_and_masked():
    points = torch.from_numpy(np.stack([_samples(400, seed=10), _samples(400, seed=11)]))
    mask = torch.ones(2, 400, dtype=torch.bool)
    mask[1, 300:] = False
    batched = estimate_normals(points, mask=mask)
    first = estimate_normals(points[0])
    second = estimate_normals(points[1, :300])
    torch.testing.assert_close(batched[0].abs(), first.abs(), atol=1e-12, rtol=0)
    torch.testing.assert_close(batched[1, :300].abs(), second.abs(), atol=1e-12, rtol=0)
    assert torch.all(batched[1, 300:] == 0)
    points[1, 300:] = float("nan")
    torch.testing.assert_close(estimate_normals(points, mask=mask), batched, atol=0, rtol=0)


def test_kd_tree_pairs_are_nearest_neighbours():
    source, target, _ = _problem(count=600)
    result = icp(
        torch.from_numpy(source), torch.from_numpy(target), max_correspondence_distance=1.0
    )
    distance, _ = cKDTree(target).query(_apply(result.transform.numpy(), source))
    assert float(result.rmse) == pytest.approx(np.sqrt(np.mean(distance**2)), abs=1e-12)


def _cloud(count: int = 10) -> torch.Tensor:
    return torch.rand(count, 3, generator=torch.Generator().manual_seed(0), dtype=torch.float64)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(source=torch.rand(10, 2)), r"source: expected shape \(\.\.\., N, 3\), got \(10, 2\)"),
        (dict(target=[torch.rand(10, 4)]), r"target\[0\]: expected shape \(N, 3\)"),
        (dict(source=torch.full((10, 3), float("nan"))), "source: contains NaN or infinite"),
        (dict(target=torch.full((10, 3), float("inf"))), "target: contains NaN or infinite"),
        (dict(source=torch.rand(2, 3)), "source: point_to_point needs at least 3 valid points"),
        (
            dict(target=torch.rand(5, 3), method="point_to_plane"),
            "target: point_to_plane needs at least 6 valid points per cloud, cloud 0 has 5",
        ),
        (dict(source=torch.zeros(0, 3)), "source: point_to_point needs at least 3"),
        (dict(source=torch.ones(10, 3, dtype=torch.int64)), "source: expected floating point"),
        (
            dict(method="point_to_line"),
            "method: expected one of point_to_point, point_to_plane, plane_to_plane",
        ),
        (dict(backend="pcl"), "backend: expected one of torch, open3d"),
        (dict(neighbor_search="octree"), "neighbor_search: expected one of auto, kdtree"),
        (dict(init=torch.eye(3)), r"init: expected shape \(\.\.\., 4, 4\)"),
        (dict(init=2.0 * torch.eye(4)), "init: expected rigid transforms"),
        (dict(init=torch.diag(torch.tensor([1.0, 1.0, -1.0, 1.0]))), "init: expected rigid"),
        (dict(init=torch.full((4, 4), float("nan"))), "init: contains NaN"),
        (dict(max_correspondence_distance=0.0), "max_correspondence_distance: expected a positive"),
        (dict(max_correspondence_distance=float("nan")), "max_correspondence_distance"),
        (dict(max_iterations=-1), "max_iterations: expected a non-negative integer"),
        (dict(max_iterations=2.5), "max_iterations"),
        (dict(tolerance=-1.0), "tolerance: expected a finite non-negative"),
        (dict(epsilon=0.0), r"epsilon: expected a value in \(0, 1\]"),
        (dict(num_neighbors=2), "num_neighbors: expected at least 3"),
        (
            dict(source_mask=torch.ones(9, dtype=torch.bool)),
            r"source_mask: expected a bool tensor of shape \(10,\)",
        ),
        (
            dict(method="point_to_plane", target_normals=torch.rand(9, 3)),
            r"target_normals: expected the shape of its cloud \(10, 3\)",
        ),
        (
            dict(method="point_to_plane", target_normals=torch.zeros(10, 3)),
            "target_normals: contains zero-length normals",
        ),
        (dict(source=[]), "source: expected at least one cloud"),
        (dict(source=3.0), "source: expected a numpy array or torch tensor"),
    ],
)
def test_bad_inputs_raise(kwargs, message):
    arguments = dict(source=_cloud(), target=_cloud())
    arguments.update(kwargs)
    with pytest.raises(ValueError, match=message):
        icp(**arguments)


def test_estimate_normals_bad_inputs():
    with pytest.raises(ValueError, match="k: expected at least 3"):
        estimate_normals(_cloud(), k=2)
    with pytest.raises(ValueError, match="points: needs at least 3 valid points|points: normal"):
        estimate_normals(_cloud(2))
    with pytest.raises(ValueError, match="points: contains NaN"):
        estimate_normals(torch.full((5, 3), float("nan")))


def test_rotation_from_twist_matches_scipy_at_every_angle():
    # ICP's own Rodrigues formula (no general conversion per iteration): from the Taylor branch
    # below 1e-4 rad, across its threshold, to half turns, against scipy.
    from posenet.geometry.icp import _rotvec_to_rotmat

    rng = np.random.default_rng(3)
    axes = rng.normal(size=(7, 3))
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    angles = np.array([0.0, 1e-9, 3e-5, 9.9e-5, 1.01e-4, 0.3, 3.1])
    rotvecs = axes * angles[:, None]
    rotations = _rotvec_to_rotmat(torch.from_numpy(rotvecs))
    np.testing.assert_allclose(
        rotations.numpy(), Rotation.from_rotvec(rotvecs).as_matrix(), atol=1e-15, rtol=0
    )
