import numpy as np
import pytest
import roma
import torch

from posenet.geometry.procrustes import umeyama, umeyama_with_validity
from posenet.geometry.rotations import random_rotations, to_matrix

DTYPES = [torch.float32, torch.float64]
TOL = {torch.float32: 2e-5, torch.float64: 1e-11}


def _similarity_problem(batch, n, dtype, seed, noise=0.0):
    gen = torch.Generator().manual_seed(seed)
    R = random_rotations(batch, generator=gen, dtype=torch.float64)
    scale = torch.rand(batch, generator=gen, dtype=torch.float64) * 3.0 + 0.2
    t = torch.randn(*batch, 3, generator=gen, dtype=torch.float64)
    src = torch.randn(*batch, n, 3, generator=gen, dtype=torch.float64)
    dst = scale[..., None, None] * src @ R.transpose(-1, -2) + t[..., None, :]
    dst = dst + noise * torch.randn(dst.shape, generator=gen, dtype=torch.float64)
    return src.to(dtype), dst.to(dtype), scale.to(dtype), R.to(dtype), t.to(dtype)


def _numpy_umeyama(src, dst, w, with_scale=True):
    """Umeyama (1991), eqs. 34-42, written from the paper in float64 numpy."""
    w = w / w.sum()
    mu_x, mu_y = w @ src, w @ dst
    xc, yc = src - mu_x, dst - mu_y
    sigma = (yc * w[:, None]).T @ xc
    U, D, Vt = np.linalg.svd(sigma)
    S = np.diag([1.0, 1.0, np.sign(np.linalg.det(U) * np.linalg.det(Vt))])
    R = U @ S @ Vt
    var_x = w @ (xc**2).sum(1)
    c = np.trace(np.diag(D) @ S) / var_x if with_scale else 1.0
    return c, R, mu_y - c * R @ mu_x


@pytest.mark.parametrize("dtype", DTYPES)
def test_recovers_a_known_similarity_batched(dtype):
    src, dst, scale, R, t = _similarity_problem((4, 5), 50, dtype, seed=0)
    s_fit, R_fit, t_fit = umeyama(src, dst)
    assert s_fit.shape == (4, 5) and R_fit.shape == (4, 5, 3, 3) and t_fit.shape == (4, 5, 3)
    assert R_fit.dtype == dtype
    torch.testing.assert_close(s_fit, scale, atol=TOL[dtype] * 10, rtol=TOL[dtype])
    torch.testing.assert_close(R_fit, R, atol=TOL[dtype] * 10, rtol=0)
    torch.testing.assert_close(t_fit, t, atol=TOL[dtype] * 10, rtol=0)


@pytest.mark.parametrize("dtype", DTYPES)
def test_weighted_noisy_fit_equals_numpy_oracle_and_roma(dtype):
    src, dst, *_ = _similarity_problem((6,), 40, dtype, seed=1, noise=0.3)
    weights = torch.rand(6, 40, generator=torch.Generator().manual_seed(2), dtype=dtype)
    s_fit, R_fit, t_fit = umeyama(src, dst, weights)
    for b in range(6):
        c, R_np, t_np = _numpy_umeyama(
            src[b].double().numpy(), dst[b].double().numpy(), weights[b].double().numpy()
        )
        np.testing.assert_allclose(float(s_fit[b]), c, rtol=TOL[dtype] * 10)
        np.testing.assert_allclose(R_fit[b].double().numpy(), R_np, atol=TOL[dtype] * 10)
        np.testing.assert_allclose(t_fit[b].double().numpy(), t_np, atol=TOL[dtype] * 50)
    R_roma, t_roma, s_roma = roma.rigid_points_registration(src, dst, weights, compute_scaling=True)
    torch.testing.assert_close(R_fit, R_roma, atol=TOL[dtype] * 10, rtol=0)
    torch.testing.assert_close(t_fit, t_roma, atol=TOL[dtype] * 50, rtol=0)
    torch.testing.assert_close(s_fit, s_roma, atol=0, rtol=TOL[dtype] * 10)


@pytest.mark.parametrize("dtype", DTYPES)
def test_rigid_fit_is_kabsch_with_unit_scale(dtype):
    src, dst, *_ = _similarity_problem((5,), 30, dtype, seed=3, noise=0.2)
    s_fit, R_fit, t_fit = umeyama(src, dst, with_scale=False)
    torch.testing.assert_close(s_fit, torch.ones(5, dtype=dtype))
    R_roma, t_roma = roma.rigid_points_registration(src, dst)
    torch.testing.assert_close(R_fit, R_roma, atol=TOL[dtype] * 10, rtol=0)
    torch.testing.assert_close(t_fit, t_roma, atol=TOL[dtype] * 50, rtol=0)


def test_the_fit_is_a_stationary_point_of_the_weighted_cost():
    src, dst, *_ = _similarity_problem((), 25, torch.float64, seed=4, noise=0.5)
    weights = torch.rand(25, generator=torch.Generator().manual_seed(5), dtype=torch.float64)
    s_fit, R_fit, t_fit = umeyama(src, dst, weights)
    log_scale = torch.log(s_fit).clone().requires_grad_(True)
    rotvec = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    t = t_fit.clone().requires_grad_(True)
    R = R_fit @ to_matrix(rotvec, "axis_angle")
    residual = dst - (torch.exp(log_scale) * src @ R.T + t)
    cost = (weights * (residual**2).sum(-1)).sum()
    cost.backward()
    for grad in (log_scale.grad, rotvec.grad, t.grad):
        assert float(grad.abs().max()) < 1e-9


@pytest.mark.parametrize("dtype", DTYPES)
def test_reflection_is_corrected(dtype):
    # A mirrored, noisy copy: the unconstrained orthogonal fit is a reflection.
    gen = torch.Generator().manual_seed(6)
    src = torch.randn(30, 3, generator=gen, dtype=torch.float64) * torch.tensor([3.0, 2.0, 0.3])
    dst = src * torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64)
    dst = dst + 0.05 * torch.randn(30, 3, generator=gen, dtype=torch.float64)
    covariance = (dst - dst.mean(0)).T @ (src - src.mean(0))
    U, _, Vt = torch.linalg.svd(covariance)
    assert float(torch.linalg.det(U @ Vt)) < 0
    s_fit, R_fit, t_fit = umeyama(src.to(dtype), dst.to(dtype))
    assert abs(float(torch.linalg.det(R_fit)) - 1.0) < 1e-5
    c, R_np, _ = _numpy_umeyama(src.numpy(), dst.numpy(), np.ones(30))
    np.testing.assert_allclose(R_fit.double().numpy(), R_np, atol=TOL[dtype] * 10)
    np.testing.assert_allclose(float(s_fit), c, rtol=TOL[dtype] * 10)


def test_zero_weight_points_are_ignored_and_integer_weights_duplicate_points():
    src, dst, *_ = _similarity_problem((), 20, torch.float64, seed=7, noise=0.3)
    garbage = (
        torch.randn(5, 3, generator=torch.Generator().manual_seed(8), dtype=torch.float64) * 100
    )
    weights = torch.cat([torch.ones(20), torch.zeros(5)]).double()
    with_garbage = umeyama(torch.cat([src, garbage]), torch.cat([dst, -garbage]), weights)
    for a, b in zip(with_garbage, umeyama(src, dst)):
        torch.testing.assert_close(a, b)
    doubled = torch.ones(20, dtype=torch.float64)
    doubled[:4] = 2.0
    duplicated = umeyama(torch.cat([src, src[:4]]), torch.cat([dst, dst[:4]]))
    for a, b in zip(umeyama(src, dst, doubled), duplicated):
        torch.testing.assert_close(a, b)


def test_planar_points_are_enough():
    gen = torch.Generator().manual_seed(9)
    src = torch.randn(10, 3, generator=gen, dtype=torch.float64)
    src[:, 2] = 0.0
    R = random_rotations((), generator=gen, dtype=torch.float64)
    scale, R_fit, _ = umeyama(src, 0.5 * src @ R.T)
    torch.testing.assert_close(R_fit, R)
    torch.testing.assert_close(scale, torch.tensor(0.5, dtype=torch.float64))


def test_gradcheck_and_finite_gradient_at_repeated_singular_values():
    src, dst, *_ = _similarity_problem((2,), 6, torch.float64, seed=10, noise=0.3)
    weights = torch.rand(2, 6, generator=torch.Generator().manual_seed(11), dtype=torch.float64)
    inputs = (src.requires_grad_(True), dst.requires_grad_(True), weights.requires_grad_(True))
    assert torch.autograd.gradcheck(lambda a, b, w: umeyama(a, b, w), inputs)
    # An isotropic set (a cube's corners) has a covariance proportional to I: three equal
    # singular values, where plain SVD backward divides by zero.
    cube = torch.tensor(
        [[x, y, z] for x in (-1.0, 1.0) for y in (-1.0, 1.0) for z in (-1.0, 1.0)],
        dtype=torch.float64,
    )
    src = cube.clone().requires_grad_(True)
    dst = cube.clone().requires_grad_(True)
    scale, R, t = umeyama(src, dst)
    (scale + R.sum() + t.sum()).backward()
    assert bool(torch.isfinite(src.grad).all()) and bool(torch.isfinite(dst.grad).all())


def test_mixed_dtypes_promote():
    src, dst, *_ = _similarity_problem((), 10, torch.float64, seed=12)
    scale, R, t = umeyama(src.float(), dst)
    assert scale.dtype == R.dtype == t.dtype == torch.float64


def test_batched_validity_flags_only_the_degenerate_element():
    src, dst, *_ = _similarity_problem((3, 2), 12, torch.float64, seed=13)
    src[1, 0] = torch.linspace(0, 1, 12, dtype=torch.float64)[:, None] * torch.tensor(
        [1.0, 2.0, 3.0]
    )
    scale, R, t, valid = umeyama_with_validity(src, dst)
    expected = torch.ones(3, 2, dtype=torch.bool)
    expected[1, 0] = False
    assert torch.equal(valid, expected)
    assert (
        bool(torch.isnan(scale[1, 0]))
        and bool(torch.isnan(R[1, 0]).all())
        and bool(torch.isnan(t[1, 0]).all())
    )
    single = umeyama(src[2, 1], dst[2, 1])
    torch.testing.assert_close(R[2, 1], single[1])
    with pytest.raises(ValueError, match=r"src: .*collinear points at batch index \(1, 0\)"):
        umeyama(src, dst)


@pytest.mark.parametrize("dtype", DTYPES)
def test_degenerate_sets_raise(dtype):
    line = torch.linspace(-1.0, 2.0, 20, dtype=dtype)[:, None] * torch.tensor(
        [0.3, -1.0, 2.0], dtype=dtype
    )
    point = torch.tensor([0.4, 0.5, 1.5], dtype=dtype).expand(20, 3).clone()
    generic = torch.randn(20, 3, generator=torch.Generator().manual_seed(14), dtype=dtype)
    with pytest.raises(ValueError, match="src: .*collinear"):
        umeyama(line, generic)
    with pytest.raises(ValueError, match="src: .*coincident"):
        umeyama(point, generic)
    with pytest.raises(ValueError, match="dst: .*collinear"):
        umeyama(generic, line + 1.0)
    with pytest.raises(ValueError, match="dst: .*coincident"):
        umeyama(generic, torch.zeros(20, 3, dtype=dtype))
    # Collinear up to rounding far from the origin is still collinear.
    with pytest.raises(ValueError, match="src"):
        umeyama(line + 1000.0, generic)


def test_too_few_points_raise():
    with pytest.raises(ValueError, match="src: expected at least 3 points, got 2"):
        umeyama(torch.randn(2, 3), torch.randn(2, 3))
    weights = torch.ones(4, 6)
    weights[2, 2:] = 0.0
    with pytest.raises(
        ValueError,
        match=r"weights: expected at least 3 points with weight > 0, got 2 at batch index \(2,\)",
    ):
        umeyama(torch.randn(4, 6, 3), torch.randn(4, 6, 3), weights)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"src": torch.randn(5, 2)}, r"src: expected shape \(\.\.\., N, 3\)"),
        ({"dst": torch.randn(6, 3)}, "src, dst: expected the same shape"),
        ({"src": torch.ones(5, 3, dtype=torch.int64)}, "src: expected a floating-point"),
        ({"dst": np.ones((5, 3))}, "dst: expected a torch.Tensor"),
        ({"weights": torch.ones(4)}, r"weights: expected shape \(5,\)"),
        ({"weights": -torch.ones(5)}, "weights: expected values >= 0"),
        ({"weights": torch.tensor([1.0, 1.0, float("nan"), 1.0, 1.0])}, "weights: expected finite"),
        ({"src": torch.tensor([[float("nan"), 0.0, 0.0]] * 5)}, "src: expected finite"),
        ({"dst": torch.full((5, 3), float("inf"))}, "dst: expected finite"),
    ],
)
def test_bad_inputs_raise(kwargs, message):
    args = {"src": torch.randn(5, 3), "dst": torch.randn(5, 3), "weights": None} | kwargs
    with pytest.raises(ValueError, match=message):
        umeyama(**args)
    with pytest.raises(ValueError, match=message):
        umeyama_with_validity(**args)
