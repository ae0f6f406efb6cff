"""Rotation representations, rotation distances and uniform sampling on SO(3).

The five representations a rotation head can regress are converted to and from rotation
matrices by :func:`to_matrix` and :func:`from_matrix`; their names and dimensions are
:data:`REPRESENTATIONS`. Conversions delegate to roma where it has the function.

Convention:
    Rotation matrices act on column vectors (``x' = R x``). The representations are

    - ``"euler"``: extrinsic x-y-z angles in radians, as scipy's ``Rotation.from_euler("xyz")``
      (first about the fixed x axis, then y, then z: ``R = Rz @ Ry @ Rx``);
    - ``"axis_angle"``: the rotation vector (unit axis times angle), as scipy's ``as_rotvec``;
    - ``"quaternion"``: scalar-last ``(x, y, z, w)``, as scipy and roma;
    - ``"rot6d"``: the first two columns of ``R``, ``[R[:, 0], R[:, 1]]`` (Zhou et al. 2019;
      PyTorch3D uses rows instead), mapped back by Gram-Schmidt;
    - ``"rot9d"``: ``R`` flattened row-major, mapped back by the SVD projection onto SO(3) with
      the determinant correction (Levinson et al. 2020), whose backward pass stays finite when
      singular values coincide.
"""

from __future__ import annotations

from typing import Any

import roma
import torch
from torch import Tensor

from posenet.geometry.checks import check_rotation_matrix

__all__ = [
    "REPRESENTATIONS",
    "check_representation",
    "chordal_distance",
    "from_matrix",
    "geodesic_distance",
    "random_rotations",
    "rotation_angle",
    "to_matrix",
]

REPRESENTATIONS: dict[str, int] = {
    "euler": 3,
    "axis_angle": 3,
    "quaternion": 4,
    "rot6d": 6,
    "rot9d": 9,
}

# Relative size below which the two 6D vectors count as parallel and a 9D matrix as rank < 2,
# in units of the dtype's machine epsilon: well above rounding noise, far below real outputs.
_RANK_RTOL_EPS = 100.0


def check_representation(representation: str, name: str = "representation") -> int:
    """The dimension of a rotation representation; a ValueError listing the valid names otherwise.

    Args:
        representation: one of :data:`REPRESENTATIONS`.
        name: the argument's name in the caller, which starts the message (a config's key, such
            as ``"rotation"``).

    Returns:
        the number of values the representation uses (3, 4, 6 or 9).

    Raises:
        ValueError: an unknown name; the message lists the valid ones.
    """
    if representation not in REPRESENTATIONS:
        raise ValueError(
            f"{name}: unknown representation {representation!r}; "
            f"expected one of {sorted(REPRESENTATIONS)}"
        )
    return REPRESENTATIONS[representation]


def _check_float_tensor(x: Tensor, name: str) -> None:
    if not isinstance(x, Tensor):
        raise ValueError(f"{name}: expected a torch.Tensor, got {type(x).__name__}")
    if not x.is_floating_point():
        raise ValueError(f"{name}: expected a floating-point tensor, got dtype {x.dtype}")
    # A finite sum proves every value finite; the element test runs only when it is not.
    if not (bool(torch.isfinite(x.sum())) or bool(torch.isfinite(x).all())):
        raise ValueError(f"{name}: expected finite values, got NaN or inf")


def _check_matrix(R: Tensor, name: str) -> None:
    _check_float_tensor(R, name)
    if R.dim() < 2 or R.shape[-2:] != (3, 3):
        raise ValueError(f"{name}: expected shape (..., 3, 3), got {tuple(R.shape)}")


def to_matrix(x: Tensor, representation: str) -> Tensor:
    """Map a raw network output in the given representation to a rotation matrix.

    Unnormalised outputs are accepted: any non-zero 4-vector for ``"quaternion"``, any 6-vector
    whose two 3-vectors are not parallel for ``"rot6d"``, any 9-vector whose 3x3 matrix has
    rank at least 2 for ``"rot9d"`` (the projection onto SO(3) is then unique). Every mapping
    is differentiable; ``"rot9d"`` is the SVD projection of ``roma.special_procrustes``
    (posenet's own faster backward pass on the CPU), whose backward pass is finite at an exact
    rotation.

    Args:
        x: encodings, shape (..., D) with D = ``REPRESENTATIONS[representation]``.
        representation: one of ``"euler"``, ``"axis_angle"``, ``"quaternion"``, ``"rot6d"``,
            ``"rot9d"``.

    Returns:
        rotation matrices, shape (..., 3, 3), same device as ``x`` and same dtype, except
        float16 and bfloat16 inputs (a head under mixed precision), which are computed and
        returned in float32.

    Raises:
        ValueError: unknown representation (the message lists the valid names), wrong last
            dimension, NaN or inf, a zero quaternion, parallel 6D vectors, a 9D matrix of rank
            below 2.

    Convention:
        See the module docstring; rot6d is columns, rot9d is row-major.

    Example:
        >>> to_matrix(torch.tensor([0.0, 0.0, 0.0, 2.0]), "quaternion")
        tensor([[1., 0., 0.],
                [0., 1., 0.],
                [0., 0., 1.]])
    """
    dim = check_representation(representation)
    _check_float_tensor(x, "x")
    if x.dim() < 1 or x.shape[-1] != dim:
        raise ValueError(
            f"x: expected shape (..., {dim}) for representation {representation!r}, "
            f"got {tuple(x.shape)}"
        )
    if x.dtype in (torch.float16, torch.bfloat16):
        # A head under mixed precision emits half floats: 8 to 11 bits of mantissa cannot tell
        # a degenerate input from a valid one, and SVD has no half kernels.
        x = x.float()
    rtol = _RANK_RTOL_EPS * torch.finfo(x.dtype).eps
    if representation == "euler":
        return _extrinsic_xyz_to_matrix(x)
    if representation == "axis_angle":
        return roma.rotvec_to_rotmat(x)
    if representation == "quaternion":
        norm = torch.linalg.vector_norm(x, dim=-1, keepdim=True)
        if bool((norm <= 0).any()):
            raise ValueError("x: expected non-zero quaternions, got a zero 4-vector")
        return roma.unitquat_to_rotmat(x / norm)
    if representation == "rot6d":
        columns = x.unflatten(-1, (2, 3))
        first, second = columns.unbind(-2)
        cross = torch.linalg.vector_norm(torch.linalg.cross(first, second), dim=-1)
        scale = torch.linalg.vector_norm(first, dim=-1) * torch.linalg.vector_norm(second, dim=-1)
        if bool((cross <= rtol * scale).any()):
            raise ValueError(
                "x: expected two non-parallel, non-zero 3-vectors, got a degenerate 6D input"
            )
        return roma.special_gramschmidt(columns.transpose(-1, -2))
    M = x.unflatten(-1, (3, 3))
    # The cofactors (cross products of rows) have norm ~ s1 * s2: zero iff rank(M) < 2.
    r0, r1, r2 = M.unbind(-2)
    cofactors = torch.stack(
        [torch.linalg.cross(r1, r2), torch.linalg.cross(r2, r0), torch.linalg.cross(r0, r1)], dim=-2
    )
    cofactor_norm = torch.linalg.matrix_norm(cofactors)
    if bool((cofactor_norm <= rtol * torch.linalg.matrix_norm(M) ** 2).any()):
        raise ValueError("x: expected a 9D input whose 3x3 matrix has rank >= 2, got rank < 2")
    return _special_procrustes(M)


def _det3(A: Tensor) -> Tensor:
    # Triple product of the rows: elementwise, unlike torch.linalg.det's batched LU.
    r0, r1, r2 = A.unbind(-2)
    return (r0 * torch.linalg.cross(r1, r2)).sum(-1)


# Damping of 1 / (s_i + s_j) in the backward pass where the projection is not unique (two
# signed singular values cancel): t / (t^2 + eps^2), bounded by 1 / (2 eps), as roma's default.
_PROCRUSTES_GRADIENT_EPS = 1e-5


class _SpecialProcrustes(torch.autograd.Function):
    """The rotation nearest to M in the Frobenius norm, U diag(1, 1, det(U V^T)) V^T.

    The values and gradients of ``roma.special_procrustes(M, method="svd")`` (checked against
    it in the tests) at 60% of the cost of its forward and backward pass for 3x3 matrices on
    the CPU: the gradient is U K V^T with K = (X - X^T) / (s_i + s_j) and X = U^T G V, computed
    with 3x3 products instead of roma's general-dimension einsum. Reverse mode only (no
    forward-mode AD or vmap rule).
    """

    @staticmethod
    def forward(ctx: Any, M: Tensor) -> Tensor:
        U, S, Vh = torch.linalg.svd(M)
        sign = torch.sign(_det3(U) * _det3(Vh))
        flip = torch.cat([torch.ones_like(S[..., :2]), sign[..., None]], dim=-1)
        U = U * flip[..., None, :]
        S = S * flip
        ctx.save_for_backward(U, S, Vh)
        return U @ Vh

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx: Any, grad: Tensor) -> Tensor:
        U, S, Vh = ctx.saved_tensors
        with torch.autocast(U.device.type, enabled=False):
            X = U.mT @ grad.to(U.dtype) @ Vh.mT
            pair_sum = S[..., :, None] + S[..., None, :]
            K = (X - X.mT) * (pair_sum / (pair_sum.square() + _PROCRUSTES_GRADIENT_EPS**2))
            return U @ K @ Vh


def _special_procrustes(M: Tensor) -> Tensor:
    if M.device.type != "cpu":
        # Measured on the CPU only; batched 3x3 SVD is slow on GPUs, where roma's default
        # (Horn's closed form) is kept.
        return roma.special_procrustes(M)
    # Autocast would run the products in half precision.
    with torch.autocast(M.device.type, enabled=False):
        return _SpecialProcrustes.apply(M)


def _extrinsic_xyz_to_matrix(angles: Tensor) -> Tensor:
    # R = Rz(c) @ Ry(b) @ Rx(a) written out: a third of the cost of roma.euler_to_rotmat, which
    # composes three quaternions, and the Euler head's training step is dominated by it.
    ca, cb, cc = torch.cos(angles).unbind(-1)
    sa, sb, sc = torch.sin(angles).unbind(-1)
    rows = (
        (cb * cc, sa * sb * cc - ca * sc, ca * sb * cc + sa * sc),
        (cb * sc, sa * sb * sc + ca * cc, ca * sb * sc - sa * cc),
        (-sb, sa * cb, ca * cb),
    )
    return torch.stack([torch.stack(row, dim=-1) for row in rows], dim=-2)


def _canonical_quaternion(q: Tensor) -> Tensor:
    x, y, z, w = q.unbind(-1)
    # Of q and -q keep the one with w > 0; at w == 0 the first non-zero of x, y, z is positive.
    flip = (w < 0) | ((w == 0) & ((x < 0) | ((x == 0) & ((y < 0) | ((y == 0) & (z < 0))))))
    return torch.where(flip[..., None], -q, q)


def from_matrix(R: Tensor, representation: str) -> Tensor:
    """The encoding of rotation matrices in the given representation.

    Args:
        R: rotation matrices, shape (..., 3, 3).
        representation: one of ``"euler"``, ``"axis_angle"``, ``"quaternion"``, ``"rot6d"``,
            ``"rot9d"``.

    Returns:
        encodings, shape (..., D) with D = ``REPRESENTATIONS[representation]``.

    Raises:
        ValueError: unknown representation, wrong shape, NaN or inf, or ``R`` not a rotation
            (``R^T R`` off the identity by more than
            :data:`~posenet.geometry.checks.RIGID_TOLERANCE`, 1e-4 in any dtype, or det <= 0).

    Convention:
        - quaternion: ``(x, y, z, w)`` with the canonical sign ``w >= 0``; at ``w == 0`` (an
          angle of pi) the first non-zero of ``x, y, z`` is positive, as scipy's
          ``as_quat(canonical=True)``.
        - axis_angle: the angle is in [0, pi]; at pi the axis follows the quaternion's sign.
        - euler: equal to scipy's ``as_euler("xyz")``, angles in (-pi, pi], the second in
          [-pi/2, pi/2]; at gimbal lock the third angle is 0, as scipy does.
    """
    check_representation(representation)
    _check_matrix(R, "R")
    check_rotation_matrix(R, "R")
    if representation == "euler":
        return roma.rotmat_to_euler("xyz", R)
    if representation == "rot6d":
        return R[..., :, :2].transpose(-1, -2).flatten(-2)
    if representation == "rot9d":
        return R.flatten(-2)
    q = _canonical_quaternion(roma.rotmat_to_unitquat(R))
    if representation == "quaternion":
        return q
    # q already has w >= 0; roma's shortest-arc flip would negate the axis at exactly pi.
    return roma.unitquat_to_rotvec(q, shortest_arc=False)


def _angle_of(Q: Tensor) -> Tensor:
    # From the unit quaternion (Markley's method is accurate everywhere): 2 atan2(|v|, |w|)
    # keeps full precision near 0 and pi, and its gradient is finite at both.
    q = roma.rotmat_to_unitquat(Q)
    return 2.0 * torch.atan2(torch.linalg.vector_norm(q[..., :3], dim=-1), q[..., 3].abs())


def geodesic_distance(R1: Tensor, R2: Tensor) -> Tensor:
    """The angle of the relative rotation ``R1^T R2``, in radians.

    Computed from the unit quaternion of ``R1^T R2`` as ``2 atan2(|q_xyz|, |q_w|)``, which is
    accurate to machine precision near 0 and near pi (unlike ``acos((tr - 1) / 2)``), and whose
    gradient is finite everywhere, including at 0 and pi (where it is a subgradient).

    Args:
        R1: rotation matrices, shape (..., 3, 3).
        R2: rotation matrices, shape (..., 3, 3), broadcastable with ``R1``.

    Returns:
        angles in [0, pi], shape (...) (the broadcast batch shape).

    Raises:
        ValueError: wrong shapes, NaN or inf.

    Example:
        >>> R = to_matrix(torch.tensor([0.0, 0.0, 0.5]), "axis_angle")
        >>> geodesic_distance(torch.eye(3), R)
        tensor(0.5000)
    """
    _check_matrix(R1, "R1")
    _check_matrix(R2, "R2")
    return _angle_of(R1.transpose(-1, -2) @ R2)


def rotation_angle(R: Tensor) -> Tensor:
    """The angle of rotations, in radians, computed as stably as :func:`geodesic_distance`.

    Args:
        R: rotation matrices, shape (..., 3, 3).

    Returns:
        angles in [0, pi], shape (...).

    Raises:
        ValueError: wrong shape, NaN or inf.
    """
    _check_matrix(R, "R")
    return _angle_of(R)


def chordal_distance(R1: Tensor, R2: Tensor) -> Tensor:
    """The Frobenius norm of ``R1 - R2``, equal to ``2 sqrt(2) sin(angle / 2)`` for rotations.

    Args:
        R1: rotation matrices, shape (..., 3, 3).
        R2: rotation matrices, shape (..., 3, 3), broadcastable with ``R1``.

    Returns:
        distances in [0, 2 sqrt(2)], shape (...).

    Raises:
        ValueError: wrong shapes, NaN or inf.
    """
    _check_matrix(R1, "R1")
    _check_matrix(R2, "R2")
    return torch.linalg.matrix_norm(R1 - R2)


def random_rotations(
    size: int | tuple[int, ...] = (),
    generator: torch.Generator | None = None,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str | None = None,
) -> Tensor:
    """Rotation matrices drawn uniformly (from the Haar measure) on SO(3).

    Uses Shoemake's uniform unit quaternions (``roma.random_rotmat``). The angle of a uniform
    rotation is not uniform: its density is ``(1 - cos a) / pi`` on [0, pi], mean about 126.5 deg.

    Args:
        size: batch shape, an int ``n`` for (n,) or a tuple (``()`` for one rotation).
        generator: random number generator; the same generator state gives the same rotations.
        dtype: floating-point dtype of the result.
        device: device of the result (the generator must live on it).

    Returns:
        rotation matrices, shape (*size, 3, 3).

    Raises:
        ValueError: negative sizes or a non-floating dtype.
    """
    shape = (size,) if isinstance(size, int) else tuple(size)
    if any(not isinstance(n, int) or n < 0 for n in shape):
        raise ValueError(f"size: expected non-negative ints, got {size!r}")
    if not dtype.is_floating_point:
        raise ValueError(f"dtype: expected a floating-point dtype, got {dtype}")
    return roma.random_rotmat(shape, dtype=dtype, device=device, generator=generator)
