import math
import warnings

import numpy as np
import pytest
import roma
import torch
from scipy import stats
from scipy.spatial.transform import Rotation

from posenet.geometry.rotations import (
    REPRESENTATIONS,
    chordal_distance,
    from_matrix,
    geodesic_distance,
    random_rotations,
    rotation_angle,
    to_matrix,
)

DTYPES = [torch.float32, torch.float64]
NAMES = list(REPRESENTATIONS)
# Tolerances of conversions against the float64 oracle, per dtype.
ATOL = {torch.float32: 2e-6, torch.float64: 1e-12}


def _scipy_rotations(n: int, seed: int) -> Rotation:
    return Rotation.random(n, random_state=seed)


def _as_tensor(rotations: Rotation, dtype: torch.dtype) -> torch.Tensor:
    return torch.as_tensor(rotations.as_matrix(), dtype=dtype)


def _wrap(angle: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * angle))


def test_representation_names_and_dimensions():
    assert REPRESENTATIONS == {"euler": 3, "axis_angle": 3, "quaternion": 4, "rot6d": 6, "rot9d": 9}


@pytest.mark.parametrize("dtype", DTYPES)
def test_from_matrix_euler_equals_scipy(dtype):
    R = _as_tensor(_scipy_rotations(10_000, seed=0), dtype)
    # The oracle sees the same (possibly float32-rounded) matrices.
    oracle = Rotation.from_matrix(R.double().numpy()).as_euler("xyz")
    angles = from_matrix(R, "euler").double().numpy()
    error = np.abs(_wrap(angles - oracle))
    # The first and third angles are ill-conditioned by 1 / cos(second) near gimbal lock.
    conditioning = 1.0 / np.abs(np.cos(oracle[:, 1]))
    tol = ATOL[dtype] * 10
    assert np.all(error[:, 1] <= tol)
    assert np.all(error[:, [0, 2]] <= tol * conditioning[:, None])


@pytest.mark.parametrize("dtype", DTYPES)
def test_from_matrix_axis_angle_equals_scipy(dtype):
    R = _as_tensor(_scipy_rotations(10_000, seed=1), dtype)
    oracle = Rotation.from_matrix(R.double().numpy()).as_rotvec()
    np.testing.assert_allclose(
        from_matrix(R, "axis_angle").double().numpy(), oracle, rtol=0, atol=ATOL[dtype] * 2
    )


@pytest.mark.parametrize("dtype", DTYPES)
def test_from_matrix_quaternion_equals_scipy_canonical(dtype):
    R = _as_tensor(_scipy_rotations(10_000, seed=2), dtype)
    oracle = Rotation.from_matrix(R.double().numpy()).as_quat(canonical=True)
    q = from_matrix(R, "quaternion")
    assert q.dtype == dtype
    assert bool((q[:, 3] >= 0).all())
    np.testing.assert_allclose(q.double().numpy(), oracle, rtol=0, atol=ATOL[dtype])


@pytest.mark.parametrize("dtype", DTYPES)
def test_from_matrix_rot6d_is_first_two_columns_and_rot9d_row_major(dtype):
    rotations = _scipy_rotations(10_000, seed=3)
    M = rotations.as_matrix()
    R = torch.as_tensor(M, dtype=dtype)
    expected_6d = np.concatenate([M[:, :, 0], M[:, :, 1]], axis=-1)
    np.testing.assert_allclose(from_matrix(R, "rot6d").double().numpy(), expected_6d, atol=1e-7)
    np.testing.assert_allclose(
        from_matrix(R, "rot9d").double().numpy(), M.reshape(-1, 9), atol=1e-7
    )


@pytest.mark.parametrize("dtype", DTYPES)
def test_to_matrix_equals_scipy_for_euler_axis_angle_quaternion(dtype):
    rng = np.random.default_rng(4)
    euler = rng.uniform(-4.0, 4.0, size=(10_000, 3))
    rotvec = rng.normal(size=(10_000, 3)) * 2.0
    quat = rng.normal(size=(10_000, 4)) * 3.0
    cases = {
        "euler": (euler, Rotation.from_euler("xyz", euler)),
        "axis_angle": (rotvec, Rotation.from_rotvec(rotvec)),
        "quaternion": (quat, Rotation.from_quat(quat)),
    }
    for name, (x, oracle) in cases.items():
        R = to_matrix(torch.as_tensor(x, dtype=dtype), name)
        np.testing.assert_allclose(
            R.double().numpy(), oracle.as_matrix(), atol=ATOL[dtype] * 5, err_msg=name
        )


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("name", NAMES)
def test_round_trip(dtype, name):
    R = random_rotations(10_000, generator=torch.Generator().manual_seed(5), dtype=dtype)
    back = to_matrix(from_matrix(R, name), name)
    torch.testing.assert_close(back, R, atol=ATOL[dtype] * 5, rtol=0)


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("name", NAMES)
def test_to_matrix_of_unnormalised_input_is_a_rotation(dtype, name):
    gen = torch.Generator().manual_seed(6)
    dim = REPRESENTATIONS[name]
    scales = torch.tensor([1e-3, 1.0, 1e3], dtype=dtype).repeat_interleave(1000)[:, None]
    x = torch.randn(3000, dim, generator=gen, dtype=dtype) * scales
    R = to_matrix(x, name)
    eye = torch.eye(3, dtype=dtype)
    tol = 1e-5 if dtype == torch.float32 else 1e-12
    torch.testing.assert_close(R.transpose(-1, -2) @ R, eye.expand_as(R), atol=tol, rtol=0)
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(3000, dtype=dtype), atol=tol, rtol=0)


def _numpy_svd_projection(M: np.ndarray) -> np.ndarray:
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    return U @ np.diag([1.0, 1.0, d]) @ Vt


@pytest.mark.parametrize("dtype", DTYPES)
def test_rot9d_is_the_svd_projection_of_the_row_major_matrix(dtype):
    x = torch.randn(2000, 9, generator=torch.Generator().manual_seed(7), dtype=dtype)
    R = to_matrix(x, "rot9d")
    M = x.double().numpy().reshape(-1, 3, 3)
    oracle = np.stack([_numpy_svd_projection(m) for m in M])
    np.testing.assert_allclose(R.double().numpy(), oracle, atol=ATOL[dtype] * 50)
    torch.testing.assert_close(R, roma.special_procrustes(x.reshape(-1, 3, 3), method="svd"))
    # The projection is the nearest rotation: no random rotation is closer to M.
    Q = random_rotations(2000, generator=torch.Generator().manual_seed(8), dtype=dtype)
    M_t = x.reshape(-1, 3, 3)
    assert bool((chordal_distance(R, M_t) <= chordal_distance(Q, M_t) + 1e-5).all())


@pytest.mark.parametrize("dtype", DTYPES)
def test_rot6d_is_gram_schmidt_of_the_columns(dtype):
    x = torch.randn(2000, 6, generator=torch.Generator().manual_seed(9), dtype=dtype)
    R = to_matrix(x, "rot6d")
    a = x[:, :3].double().numpy()
    b = x[:, 3:].double().numpy()
    e1 = a / np.linalg.norm(a, axis=1, keepdims=True)
    b = b - np.sum(e1 * b, axis=1, keepdims=True) * e1
    e2 = b / np.linalg.norm(b, axis=1, keepdims=True)
    oracle = np.stack([e1, e2, np.cross(e1, e2)], axis=-1)
    np.testing.assert_allclose(R.double().numpy(), oracle, atol=ATOL[dtype] * 50)
    torch.testing.assert_close(R, roma.special_gramschmidt(x.reshape(-1, 2, 3).transpose(-1, -2)))


@pytest.mark.parametrize("name", NAMES)
def test_to_matrix_gradcheck(name):
    gen = torch.Generator().manual_seed(10)
    x = torch.randn(2, REPRESENTATIONS[name], generator=gen, dtype=torch.float64)
    x.requires_grad_(True)
    assert torch.autograd.gradcheck(lambda v: to_matrix(v, name), (x,))


def test_rot9d_gradient_is_finite_at_an_exact_rotation():
    R = random_rotations(8, generator=torch.Generator().manual_seed(11), dtype=torch.float64)
    R = torch.cat([torch.eye(3, dtype=torch.float64)[None], R])
    for dtype in DTYPES:
        x = from_matrix(R, "rot9d").to(dtype).requires_grad_(True)
        target = random_rotations(9, generator=torch.Generator().manual_seed(12), dtype=dtype)
        ((to_matrix(x, "rot9d") - target) ** 2).sum().backward()
        assert bool(torch.isfinite(x.grad).all())
        assert float(x.grad.abs().max()) > 0


def test_rot9d_gradient_equals_roma():
    # posenet's projection has its own backward pass; roma's general one is the oracle, on
    # random matrices, matrices with a negative determinant and near-rotations.
    gen = torch.Generator().manual_seed(21)
    M = torch.randn(3000, 3, 3, generator=gen, dtype=torch.float64)
    M[1000:2000, 0] *= -1.0
    M[2000:] = random_rotations(1000, generator=gen, dtype=torch.float64) + 1e-3 * M[2000:]
    weights = torch.randn(3000, 3, 3, generator=gen, dtype=torch.float64)
    x = M.reshape(-1, 9).requires_grad_(True)
    (grad,) = torch.autograd.grad((to_matrix(x, "rot9d") * weights).sum(), x)
    M_roma = M.clone().requires_grad_(True)
    (oracle,) = torch.autograd.grad((roma.special_procrustes(M_roma) * weights).sum(), M_roma)
    torch.testing.assert_close(grad.reshape(-1, 3, 3), oracle, rtol=1e-9, atol=1e-9)


def test_rot9d_backward_under_autocast_stays_in_float32():
    x = torch.randn(256, 9, generator=torch.Generator().manual_seed(25))
    weights = torch.randn(256, 3, 3, generator=torch.Generator().manual_seed(26))
    a = x.clone().requires_grad_(True)
    (reference,) = torch.autograd.grad((to_matrix(a, "rot9d") * weights).sum(), a)
    b = x.clone().requires_grad_(True)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        (grad,) = torch.autograd.grad((to_matrix(b, "rot9d") * weights).sum(), b)
    torch.testing.assert_close(grad, reference, rtol=1e-5, atol=1e-6)


def test_euler_gradient_equals_roma():
    angles = torch.empty(2000, 3, dtype=torch.float64).uniform_(
        -4.0, 4.0, generator=torch.Generator().manual_seed(22)
    )
    weights = torch.randn(
        2000, 3, 3, generator=torch.Generator().manual_seed(23), dtype=torch.float64
    )
    x = angles.clone().requires_grad_(True)
    (grad,) = torch.autograd.grad((to_matrix(x, "euler") * weights).sum(), x)
    y = angles.clone().requires_grad_(True)
    (oracle,) = torch.autograd.grad((roma.euler_to_rotmat("xyz", y) * weights).sum(), y)
    torch.testing.assert_close(grad, oracle, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("name", NAMES)
def test_half_precision_head_outputs_give_float32_rotations(name):
    # Under bf16 or fp16 autocast a head's output is half precision; the conversion runs in
    # float32 instead of rejecting valid inputs as degenerate at half precision's epsilon.
    x = torch.randn(64, REPRESENTATIONS[name], generator=torch.Generator().manual_seed(24))
    for half in (torch.bfloat16, torch.float16):
        with torch.autocast("cpu", dtype=torch.bfloat16):
            R = to_matrix(x.to(half), name)
        assert R.dtype == torch.float32
        torch.testing.assert_close(R, to_matrix(x.to(half).float(), name))
        torch.testing.assert_close(R.mT @ R, torch.eye(3).expand(64, 3, 3), atol=1e-5, rtol=0)


@pytest.mark.parametrize("dtype", DTYPES)
def test_geodesic_distance_equals_scipy_magnitude(dtype):
    a = _scipy_rotations(10_000, seed=13)
    b = _scipy_rotations(10_000, seed=14)
    R1, R2 = _as_tensor(a, dtype), _as_tensor(b, dtype)
    oracle = (
        Rotation.from_matrix(R1.double().numpy()).inv() * Rotation.from_matrix(R2.double().numpy())
    ).magnitude()
    angle = geodesic_distance(R1, R2)
    assert angle.shape == (10_000,)
    np.testing.assert_allclose(angle.double().numpy(), oracle, atol=ATOL[dtype] * 5)


@pytest.mark.parametrize("offset", [1e-4, 1e-5, 1e-6, 1e-8, 0.0])
@pytest.mark.parametrize("near", ["zero", "pi"])
def test_geodesic_distance_is_accurate_near_zero_and_pi(offset, near):
    rng = np.random.default_rng(15)
    angle = offset if near == "zero" else math.pi - offset
    axes = rng.normal(size=(50, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    relative = Rotation.from_rotvec(axes * angle)
    base = _scipy_rotations(50, seed=16)
    R1 = torch.as_tensor(base.as_matrix())
    R2 = torch.as_tensor((base * relative).as_matrix())
    result = geodesic_distance(R1, R2).numpy()
    np.testing.assert_allclose(result, angle, atol=1e-6, rtol=0)
    np.testing.assert_allclose(
        result, (base.inv() * Rotation.from_matrix(R2.numpy())).magnitude(), atol=1e-6
    )


@pytest.mark.parametrize("angle", [0.0, 1e-7, 1e-3, 1.0, math.pi - 1e-7, math.pi])
def test_geodesic_distance_gradient_is_finite(angle):
    axis = torch.tensor([1.0, 2.0, -2.0], dtype=torch.float64) / 3.0
    R1 = random_rotations((), generator=torch.Generator().manual_seed(17), dtype=torch.float64)
    R2 = (R1 @ to_matrix(axis * angle, "axis_angle")).requires_grad_(True)
    R1.requires_grad_(True)
    geodesic_distance(R1, R2).backward()
    assert bool(torch.isfinite(R1.grad).all()) and bool(torch.isfinite(R2.grad).all())


def test_geodesic_distance_gradcheck_at_generic_rotations():
    gen = torch.Generator().manual_seed(18)
    R1 = random_rotations(3, generator=gen, dtype=torch.float64).requires_grad_(True)
    R2 = random_rotations(3, generator=gen, dtype=torch.float64).requires_grad_(True)
    assert torch.autograd.gradcheck(geodesic_distance, (R1, R2))


def test_geodesic_distance_broadcasts_and_keeps_batch_shape():
    gen = torch.Generator().manual_seed(19)
    R1 = random_rotations((4, 1), generator=gen)
    R2 = random_rotations((1, 5), generator=gen)
    angle = geodesic_distance(R1, R2)
    assert angle.shape == (4, 5)
    torch.testing.assert_close(angle[2, 3], geodesic_distance(R1[2, 0], R2[0, 3]))


@pytest.mark.parametrize("dtype", DTYPES)
def test_rotation_angle_and_chordal_distance(dtype):
    rotations = _scipy_rotations(5000, seed=20)
    R = _as_tensor(rotations, dtype)
    angle = rotation_angle(R)
    np.testing.assert_allclose(
        angle.double().numpy(),
        Rotation.from_matrix(R.double().numpy()).magnitude(),
        atol=ATOL[dtype] * 5,
    )
    eye = torch.eye(3, dtype=dtype)
    chordal = chordal_distance(eye, R)
    # ||I - R||_F = 2 sqrt(2) sin(angle / 2) for a rotation.
    expected = 2.0 * math.sqrt(2.0) * np.sin(rotations.magnitude() / 2.0)
    np.testing.assert_allclose(chordal.double().numpy(), expected, atol=ATOL[dtype] * 5)


def test_random_rotations_are_seeded_rotations():
    a = random_rotations((3, 4), generator=torch.Generator().manual_seed(21), dtype=torch.float64)
    b = random_rotations((3, 4), generator=torch.Generator().manual_seed(21), dtype=torch.float64)
    c = random_rotations((3, 4), generator=torch.Generator().manual_seed(22), dtype=torch.float64)
    assert a.shape == (3, 4, 3, 3) and a.dtype == torch.float64
    assert torch.equal(a, b) and not torch.equal(a, c)
    eye = torch.eye(3, dtype=torch.float64).expand_as(a)
    torch.testing.assert_close(a.transpose(-1, -2) @ a, eye)
    torch.testing.assert_close(torch.linalg.det(a), torch.ones(3, 4, dtype=torch.float64))
    assert random_rotations(5).shape == (5, 3, 3)
    assert random_rotations().shape == (3, 3)


def test_random_rotations_are_uniform_on_so3():
    R = random_rotations(20_000, generator=torch.Generator().manual_seed(23), dtype=torch.float64)
    angle = rotation_angle(R).numpy()
    # Haar measure: the angle has density (1 - cos a) / pi, CDF (a - sin a) / pi, mean pi/2 + 2/pi.
    result = stats.kstest(angle, lambda a: (a - np.sin(a)) / np.pi)
    assert result.pvalue > 1e-3
    assert abs(np.degrees(angle.mean()) - np.degrees(np.pi / 2 + 2 / np.pi)) < 1.0
    # The Haar mean of R is the zero matrix, and the axis is isotropic.
    assert float(R.mean(0).abs().max()) < 0.03
    axis = from_matrix(R, "axis_angle")
    axis = axis / axis.norm(dim=-1, keepdim=True)
    assert float(axis.mean(0).abs().max()) < 0.03
    # A uniform angle in [0, pi] would fail: its mean is 90 deg.
    wrong = np.random.default_rng(24).uniform(0.0, np.pi, 20_000)
    assert stats.kstest(wrong, lambda a: (a - np.sin(a)) / np.pi).pvalue < 1e-6


def test_convention_euler_is_extrinsic_xyz():
    a, b, c = 0.3, -0.7, 1.1
    R = to_matrix(torch.tensor([a, b, c], dtype=torch.float64), "euler")

    def elementary(axis: str, angle: float) -> torch.Tensor:
        return torch.as_tensor(
            Rotation.from_rotvec(angle * np.eye(3)["xyz".index(axis)]).as_matrix()
        )

    # Extrinsic x, then y, then z, about the fixed axes: R = Rz @ Ry @ Rx.
    torch.testing.assert_close(R, elementary("z", c) @ elementary("y", b) @ elementary("x", a))
    # A single angle rotates about its own axis: (0, 0, pi/2) maps x to y.
    Rz = to_matrix(torch.tensor([0.0, 0.0, math.pi / 2], dtype=torch.float64), "euler")
    torch.testing.assert_close(
        Rz @ torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64),
        torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64),
    )


def test_convention_quaternion_xyzw_and_canonical_sign():
    theta = 0.8
    R = to_matrix(torch.tensor([0.0, 0.0, theta], dtype=torch.float64), "axis_angle")
    expected = torch.tensor(
        [0.0, 0.0, math.sin(theta / 2), math.cos(theta / 2)], dtype=torch.float64
    )
    torch.testing.assert_close(from_matrix(R, "quaternion"), expected)
    torch.testing.assert_close(to_matrix(-expected, "quaternion"), R)
    # At pi (w = 0) the first non-zero of x, y, z is positive.
    flips = torch.diag_embed(
        torch.tensor([[1.0, -1.0, -1.0], [-1.0, 1.0, -1.0], [-1.0, -1.0, 1.0]])
    )
    torch.testing.assert_close(from_matrix(flips, "quaternion"), torch.eye(3, 4))
    R_pi = to_matrix(
        torch.tensor([0.0, -math.pi / math.sqrt(2), math.pi / math.sqrt(2)]), "axis_angle"
    )
    q = from_matrix(R_pi, "quaternion")
    assert float(q[1]) > 0 and abs(float(q[3])) < 1e-6


def test_convention_axis_angle_is_rotation_vector_with_angle_at_most_pi():
    v = torch.tensor([0.1, -0.4, 0.3], dtype=torch.float64)
    R = to_matrix(v, "axis_angle")
    torch.testing.assert_close(R @ v, v)  # the axis is fixed
    torch.testing.assert_close(rotation_angle(R), v.norm())
    # An angle above pi comes back as the equivalent shorter rotation about the opposite axis.
    u = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
    back = from_matrix(to_matrix(u * 4.0, "axis_angle"), "axis_angle")
    torch.testing.assert_close(back, -u * (2 * math.pi - 4.0))


def test_euler_at_gimbal_lock_equals_scipy():
    angles = np.array([[0.4, np.pi / 2, -0.3], [-1.2, -np.pi / 2, 0.9]])
    M = Rotation.from_euler("xyz", angles).as_matrix()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        oracle = Rotation.from_matrix(M).as_euler("xyz")
    result = from_matrix(torch.as_tensor(M), "euler").numpy()
    np.testing.assert_allclose(_wrap(result - oracle), 0.0, atol=1e-6)
    assert np.allclose(result[:, 2], 0.0)
    np.testing.assert_allclose(to_matrix(torch.as_tensor(result), "euler").numpy(), M, atol=1e-9)


@pytest.mark.parametrize("name", NAMES)
def test_batched_leading_dimensions(name):
    gen = torch.Generator().manual_seed(25)
    R = random_rotations((2, 3, 4), generator=gen, dtype=torch.float64)
    code = from_matrix(R, name)
    assert code.shape == (2, 3, 4, REPRESENTATIONS[name])
    torch.testing.assert_close(code[1, 2], from_matrix(R[1, 2], name))
    assert to_matrix(code, name).shape == (2, 3, 4, 3, 3)
    torch.testing.assert_close(to_matrix(code[0, 1, 2], name), R[0, 1, 2])


def test_unknown_representation_lists_the_valid_names():
    with pytest.raises(ValueError, match="representation") as info:
        to_matrix(torch.zeros(3), "euler_zyx")
    for name in NAMES:
        assert repr(name) in str(info.value)
    with pytest.raises(ValueError, match="representation"):
        from_matrix(torch.eye(3), "quat")


@pytest.mark.parametrize("name", NAMES)
def test_wrong_last_dimension_names_x_and_the_expected_dimension(name):
    dim = REPRESENTATIONS[name]
    with pytest.raises(ValueError, match=rf"x: expected shape \(\.\.\., {dim}\)"):
        to_matrix(torch.ones(5, dim + 1), name)


@pytest.mark.parametrize(
    ("x", "name", "message"),
    [
        (torch.tensor([0.1, float("nan"), 0.0]), "euler", "x: expected finite"),
        (torch.tensor([0.1, float("inf"), 0.0]), "axis_angle", "x: expected finite"),
        (torch.zeros(2, 4), "quaternion", "x: expected non-zero"),
        (torch.tensor([1.0, 2.0, 3.0, 2.0, 4.0, 6.0]), "rot6d", "x: expected two non-parallel"),
        (torch.tensor([0.0, 0.0, 0.0, 1.0, 0.0, 0.0]), "rot6d", "x: expected two non-parallel"),
        (torch.tensor([1.0, 2.0, 3.0, 2.0, 4.0, 6.0, -1.0, -2.0, -3.0]), "rot9d", "rank >= 2"),
        (torch.tensor([1, 0, 0, 0], dtype=torch.int64), "quaternion", "floating-point"),
    ],
)
def test_bad_encodings_raise(x, name, message):
    with pytest.raises(ValueError, match=message):
        to_matrix(x, name)


def test_rank_two_rot9d_is_accepted():
    # Rank 2 still determines the projection: the third column follows from the first two.
    x = torch.tensor([1.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0], dtype=torch.float64)
    torch.testing.assert_close(to_matrix(x, "rot9d"), torch.eye(3, dtype=torch.float64))


def test_bad_matrices_raise():
    R = torch.eye(3)
    with pytest.raises(ValueError, match=r"R: expected shape \(\.\.\., 3, 3\)"):
        from_matrix(torch.eye(4), "rot6d")
    with pytest.raises(ValueError, match="R: expected rotation matrices"):
        from_matrix(2.0 * R, "quaternion")
    with pytest.raises(ValueError, match="reflection"):
        from_matrix(torch.diag(torch.tensor([1.0, 1.0, -1.0])), "euler")
    with pytest.raises(ValueError, match="R: expected finite"):
        from_matrix(torch.full((3, 3), float("nan")), "rot9d")
    with pytest.raises(ValueError, match="R1"):
        geodesic_distance(torch.eye(2), R)
    with pytest.raises(ValueError, match="R2: expected finite"):
        geodesic_distance(R, torch.full((3, 3), float("inf")))
    with pytest.raises(ValueError, match="R1: expected a torch.Tensor"):
        chordal_distance(np.eye(3), R)
    with pytest.raises(ValueError, match="R: expected shape"):
        rotation_angle(torch.ones(3))
    with pytest.raises(ValueError, match="size"):
        random_rotations((2, -1))
    with pytest.raises(ValueError, match="dtype"):
        random_rotations(2, dtype=torch.int32)
