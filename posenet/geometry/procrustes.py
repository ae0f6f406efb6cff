"""Least-squares similarity and rigid fits between corresponding point sets (Umeyama 1991).

:func:`umeyama` fits ``dst ~ scale * R @ src + t`` and raises on unusable input;
:func:`umeyama_with_validity` fits the same way but reports degenerate elements of a batch in a
mask instead of raising, which is what RANSAC needs for its minimal samples.

Convention:
    Points are rows: ``src`` and ``dst`` have shape (..., N, 3) and the fit maps a row ``p`` of
    ``src`` to ``scale * R @ p + t``. ``R`` is a proper rotation (det +1): the reflection that
    plain SVD can return is removed by the determinant correction.
"""

from __future__ import annotations

import roma
import torch
from torch import Tensor

__all__ = ["MIN_POINTS", "umeyama", "umeyama_with_validity"]

MIN_POINTS = 3
"""The fewest points with non-zero weight a fit accepts."""

# A point set is degenerate when its covariance has rank < 2. Collinear: the sum of the 2x2
# principal minors is below _COLLINEAR_RTOL_EPS * eps * trace^2 (a ratio within a factor 9 of
# lambda2 / lambda1, and far above rounding noise, which is about eps). Coincident: the variance
# is below (_COINCIDENT_RTOL_EPS * eps)^2 times the mean squared distance from the origin.
_COLLINEAR_RTOL_EPS = 100.0
_COINCIDENT_RTOL_EPS = 1000.0


def _degenerate_spread(covariance: Tensor, second_moment: Tensor) -> tuple[Tensor, Tensor]:
    """Masks (coincident, collinear) of weighted covariances of shape (..., 3, 3)."""
    eps = torch.finfo(covariance.dtype).eps
    trace = covariance.diagonal(dim1=-2, dim2=-1).sum(-1)
    minors = 0.5 * (trace**2 - (covariance**2).sum((-1, -2)))
    coincident = trace <= (_COINCIDENT_RTOL_EPS * eps) ** 2 * second_moment
    collinear = ~coincident & (minors <= _COLLINEAR_RTOL_EPS * eps * trace**2)
    return coincident, collinear


def _fit(
    src: Tensor, dst: Tensor, weights: Tensor, with_scale: bool
) -> tuple[Tensor, Tensor, Tensor, dict[str, Tensor]]:
    """The weighted fit without input checks.

    Returns scale, R, t and the failure masks, each (...), keyed ``"too_few"``,
    ``"src_coincident"``, ``"src_collinear"``, ``"dst_coincident"``, ``"dst_collinear"``; the
    pose values are meaningless where a mask is set.
    """
    total = weights.sum(-1, keepdim=True)
    # Clamping keeps all-zero weights finite (they are flagged by too_few).
    normalised = (weights / total.clamp_min(torch.finfo(weights.dtype).tiny)).unsqueeze(-1)
    share = normalised.transpose(-1, -2)  # (..., 1, N): weighted sums as matrix products
    src_mean = share @ src  # (..., 1, 3)
    dst_mean = share @ dst
    src_centered = src - src_mean
    dst_centered = dst - dst_mean
    weighted_src = normalised * src_centered
    cross_covariance = dst_centered.transpose(-1, -2) @ weighted_src
    src_covariance = src_centered.transpose(-1, -2) @ weighted_src
    dst_covariance = dst_centered.transpose(-1, -2) @ (normalised * dst_centered)
    src_mean, dst_mean = src_mean.squeeze(-2), dst_mean.squeeze(-2)

    # roma's projection maximises <R, cross_covariance> over SO(3): the determinant-corrected
    # U diag(1, 1, d) V^T, with a backward pass that stays finite for repeated singular values.
    R = roma.special_procrustes(cross_covariance)
    src_variance = src_covariance.diagonal(dim1=-2, dim2=-1).sum(-1)
    if with_scale:
        # <R, cross_covariance> = trace(diag(1, 1, d) S), Umeyama's numerator.
        scale = (R * cross_covariance).sum((-1, -2)) / src_variance.clamp_min(
            torch.finfo(src.dtype).tiny
        )
    else:
        scale = torch.ones_like(src_variance)
    t = dst_mean - scale.unsqueeze(-1) * (R @ src_mean.unsqueeze(-1)).squeeze(-1)

    failures = {"too_few": (weights > 0).sum(-1, dtype=torch.int32) < MIN_POINTS}
    for name, mean, covariance in (
        ("src", src_mean, src_covariance),
        ("dst", dst_mean, dst_covariance),
    ):
        # The mean squared norm about the origin: the variance plus the squared mean.
        moment = covariance.diagonal(dim1=-2, dim2=-1).sum(-1) + (mean**2).sum(-1)
        failures[f"{name}_coincident"], failures[f"{name}_collinear"] = _degenerate_spread(
            covariance, moment
        )
    return scale, R, t, failures


def _all_finite(x: Tensor) -> bool:
    # A finite sum proves every value finite (one reduction); the element test runs only when
    # the sum is not (NaN, inf or overflow).
    return bool(torch.isfinite(x.sum())) or bool(torch.isfinite(x).all())


def _check_point_pairs(src: Tensor, dst: Tensor) -> None:
    # The shape and type checks of umeyama and ransac_umeyama: two floating-point (..., N, 3)
    # tensors of one shape.
    for name, value in (("src", src), ("dst", dst)):
        if not isinstance(value, Tensor):
            raise ValueError(f"{name}: expected a torch.Tensor, got {type(value).__name__}")
        if not value.is_floating_point():
            raise ValueError(f"{name}: expected a floating-point tensor, got dtype {value.dtype}")
        if value.dim() < 2 or value.shape[-1] != 3:
            raise ValueError(f"{name}: expected shape (..., N, 3), got {tuple(value.shape)}")
    if src.shape != dst.shape:
        raise ValueError(
            f"src, dst: expected the same shape (..., N, 3), got {tuple(src.shape)} and "
            f"{tuple(dst.shape)}"
        )


def _prepare(
    src: Tensor, dst: Tensor, weights: Tensor | None, check_finite: bool = True
) -> tuple[Tensor, Tensor, Tensor]:
    _check_point_pairs(src, dst)
    dtype = torch.promote_types(src.dtype, dst.dtype)
    src, dst = src.to(dtype), dst.to(dtype)
    if weights is None:
        weights = torch.ones(src.shape[:-1], dtype=dtype, device=src.device)
    else:
        if not isinstance(weights, Tensor):
            raise ValueError(f"weights: expected a torch.Tensor, got {type(weights).__name__}")
        if weights.shape != src.shape[:-1]:
            raise ValueError(
                f"weights: expected shape {tuple(src.shape[:-1])} (the leading dims of src), "
                f"got {tuple(weights.shape)}"
            )
        weights = weights.to(dtype)
        if check_finite and not _all_finite(weights):
            raise ValueError("weights: expected finite values, got NaN or inf")
        if bool((weights < 0).any()):
            raise ValueError(
                f"weights: expected values >= 0, got a minimum of {float(weights.min()):.3g}"
            )
    for name, value in (("src", src), ("dst", dst)):
        if check_finite and not _all_finite(value):
            raise ValueError(f"{name}: expected finite values, got NaN or inf")
    return src, dst, weights


def umeyama_with_validity(
    src: Tensor,
    dst: Tensor,
    weights: Tensor | None = None,
    with_scale: bool = True,
    *,
    check_finite: bool = True,
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Like :func:`umeyama`, but degenerate batch elements are flagged instead of raising.

    An element is invalid when it has fewer than 3 points of positive weight or when its
    ``src`` or ``dst`` points are coincident or collinear (weighted covariance of rank < 2, where
    the rotation is not determined). Its scale, R and t are NaN, never an identity pose.

    Args:
        src: source points, shape (..., N, 3).
        dst: corresponding destination points, shape (..., N, 3).
        weights: non-negative weights per correspondence, shape (..., N); None for all ones.
        with_scale: fit the isotropic scale; False fits a rigid transform and returns scale 1.
        check_finite: scan the inputs for NaN and inf (as scipy's ``check_finite``); callers
            that have checked them already (RANSAC, on every chunk) skip the scan.

    Returns:
        ``(scale, R, t, valid)``: scale (...), R (..., 3, 3), t (..., 3), valid (...) bool.

    Raises:
        ValueError: wrong shapes or dtypes, NaN or inf (when ``check_finite``), negative weights.
    """
    src, dst, weights = _prepare(src, dst, weights, check_finite)
    scale, R, t, failures = _fit(src, dst, weights, with_scale)
    valid = ~torch.stack(list(failures.values())).any(0)
    nan = torch.tensor(float("nan"), dtype=R.dtype, device=R.device)
    scale = torch.where(valid, scale, nan)
    R = torch.where(valid[..., None, None], R, nan)
    t = torch.where(valid[..., None], t, nan)
    return scale, R, t, valid


def _where(mask: Tensor) -> str:
    """' at batch index (i, j)' for the first True element of a batched mask, '' unbatched."""
    if mask.dim() == 0:
        return ""
    return f" at batch index {tuple(int(i) for i in torch.nonzero(mask)[0])}"


def umeyama(
    src: Tensor, dst: Tensor, weights: Tensor | None = None, with_scale: bool = True
) -> tuple[Tensor, Tensor, Tensor]:
    """The least-squares similarity (or rigid) transform mapping ``src`` onto ``dst``.

    Minimises ``sum_i w_i ||dst_i - (scale * R @ src_i + t)||^2`` in closed form (Umeyama
    1991): weighted centroids, the rotation nearest to the weighted cross-covariance with the
    determinant correction (so ``R`` is never a reflection; ``roma.special_procrustes``, the SVD
    solution computed in closed form), and the scale from the corrected singular values.
    Batched over any leading dimensions; differentiable, with a backward pass that stays finite
    when singular values coincide (``roma.special_procrustes``).

    Args:
        src: source points, shape (..., N, 3).
        dst: corresponding destination points, shape (..., N, 3).
        weights: non-negative weights per correspondence, shape (..., N); None for all ones.
            Points of weight 0 are ignored.
        with_scale: fit the isotropic scale; False fits a rigid transform (scale 1).

    Returns:
        ``(scale, R, t)``: scale (...), R (..., 3, 3), t (..., 3), in the promoted dtype of
        ``src`` and ``dst``.

    Raises:
        ValueError: wrong shapes or dtypes, NaN or inf, negative weights, fewer than 3 points of
            positive weight, or coincident or collinear ``src`` or ``dst`` points (the message
            names the first offending batch index).

    Convention:
        ``dst ~ scale * R @ src + t`` for row points, so a pose (R, t) maps the object frame
        (``src``) to the camera frame (``dst``) as DESIGN's ``x = s R p + t``.

    Example:
        >>> src = torch.eye(3)
        >>> scale, R, t = umeyama(src, 2.0 * src + 1.0)
        >>> round(float(scale), 4)
        2.0
    """
    weights_given = weights is not None
    src, dst, weights = _prepare(src, dst, weights)
    scale, R, t, failures = _fit(src, dst, weights, with_scale)
    too_few = failures.pop("too_few")
    if bool(too_few.any()):
        count = int((weights > 0).sum(-1)[too_few].reshape(-1)[0])
        name, kind = ("weights", "points with weight > 0") if weights_given else ("src", "points")
        raise ValueError(
            f"{name}: expected at least {MIN_POINTS} {kind}, got {count}{_where(too_few)}"
        )
    for key, failed in failures.items():
        if bool(failed.any()):
            name, kind = key.split("_")
            raise ValueError(
                f"{name}: expected points spanning at least a plane, got {kind} points"
                f"{_where(failed)}"
            )
    return scale, R, t
