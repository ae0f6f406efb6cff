"""Robust similarity fitting: RANSAC around Umeyama, batched over instances and hypotheses.

This is the corrected NOCS fitting used by later work (SPD, ECCV 2020): 5-point minimal samples,
an inlier threshold relative to the model diameter and the hypothesis scale, the hypothesis with
the most inliers wins, an adaptive stop at a given confidence, and a final Umeyama refit on the
winner's inliers. ``legacy=True`` gives the original NOCS behaviour instead, whose threshold of a
few metres made every point an inlier: plain Umeyama on all valid points.

All instances of a batch are processed together: hypotheses are drawn in chunks, and each chunk
fits and scores every hypothesis of every still-active instance in a few tensor operations, so
easy instances stop early while hard ones keep drawing. The fits are Umeyama's, solved in closed
form (Horn's quaternion, elementwise over all hypotheses, with no per-matrix SVD call); the
scores come from one matrix product of the hypotheses with per-point features, in cache-sized
blocks of instances on the CPU and in one block on a GPU.

Convention:
    ``dst ~ scale * R @ src + t`` for row points (see :func:`posenet.geometry.procrustes.umeyama`);
    for NOCS, ``src`` is the predicted NOCS coordinate minus 0.5 and ``dst`` the back-projected
    camera point. Failed instances keep their best estimate with ``success=False`` (NaN where no
    estimate exists); callers must check ``success``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import roma
import torch
from torch import Tensor

from posenet.geometry.procrustes import (
    MIN_POINTS,
    _check_point_pairs,
    _degenerate_spread,
    umeyama_with_validity,
)

__all__ = ["SAMPLE_SIZE", "RansacResult", "ransac_umeyama"]

SAMPLE_SIZE = 5
"""Points per minimal sample (SPD's choice; 3 is the minimum, 5 is less sensitive to noise)."""

# Upper bound on the residual matrix of one chunk (hypotheses x points, float32): a chunk draws
# fewer hypotheses rather than exceed it.
_MAX_CHUNK_ELEMENTS = 1 << 24
# Residuals scored at once on the CPU (512 KiB of float32, a core's L2 cache here).
_CPU_BLOCK_ELEMENTS = 1 << 17
# Below this, the adjugate of Horn's matrix (for |M| = 1) no longer fixes the rotation to float64
# accuracy and the SVD-based solver takes over.
_AMBIGUITY_TOLERANCE = 1e-4


@dataclass(frozen=True)
class RansacResult:
    """The outcome of :func:`ransac_umeyama` for a batch of instances.

    Attributes:
        scale: fitted scale, shape (...); 1 for rigid fits.
        R: fitted rotation, shape (..., 3, 3).
        t: fitted translation, shape (..., 3).
        inliers: the winning hypothesis' inliers, used for the refit, shape (..., N) bool.
        success: True where the fit is usable, shape (...) bool. False where the inlier ratio is
            below ``min_inlier_ratio``, the refit is degenerate, or fewer than 5 valid points
            exist. Failed instances keep the best estimate available (the winning hypothesis
            when the refit is degenerate), or NaN when there is none; never an identity.
        inlier_ratio: inliers of the winner over valid points, shape (...) (1 in legacy mode).
        iterations: hypotheses drawn, shape (...) int64 (0 in legacy mode).
    """

    scale: Tensor
    R: Tensor
    t: Tensor
    inliers: Tensor
    success: Tensor
    inlier_ratio: Tensor
    iterations: Tensor


def _check_inputs(src: Tensor, dst: Tensor, mask: Tensor | None) -> Tensor:
    _check_point_pairs(src, dst)
    if mask is None:
        mask = torch.ones(src.shape[:-1], dtype=torch.bool, device=src.device)
    elif not isinstance(mask, Tensor) or mask.dtype != torch.bool or mask.shape != src.shape[:-1]:
        given = (
            f"{mask.dtype} {tuple(mask.shape)}" if isinstance(mask, Tensor) else type(mask).__name__
        )
        raise ValueError(
            f"mask: expected a bool tensor of shape {tuple(src.shape[:-1])}, got {given}"
        )
    for name, value in (("src", src), ("dst", dst)):
        # A finite total proves every value finite; only otherwise look at the valid points.
        if not bool(torch.isfinite(value.sum())) and not bool(
            (torch.isfinite(value).all(-1) | ~mask).all()
        ):
            raise ValueError(
                f"{name}: expected finite values at valid (mask=True) points, got NaN or inf"
            )
    return mask


def _check_options(
    threshold: float,
    confidence: float,
    max_iterations: int,
    min_inlier_ratio: float,
    chunk_size: int,
) -> None:
    if not (math.isfinite(threshold) and threshold > 0):
        raise ValueError(f"threshold: expected a positive number, got {threshold!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence: expected a value in (0, 1), got {confidence!r}")
    if not (isinstance(max_iterations, int) and max_iterations >= 1):
        raise ValueError(f"max_iterations: expected an int >= 1, got {max_iterations!r}")
    if not 0.0 <= min_inlier_ratio <= 1.0:
        raise ValueError(f"min_inlier_ratio: expected a value in [0, 1], got {min_inlier_ratio!r}")
    if not (isinstance(chunk_size, int) and chunk_size >= 1):
        raise ValueError(f"chunk_size: expected an int >= 1, got {chunk_size!r}")


def _diameters(
    diameter: float | Tensor, batch: torch.Size, dtype: torch.dtype, device: torch.device
) -> Tensor:
    """A given diameter as one value per instance, shape (B,)."""
    value = torch.as_tensor(diameter, dtype=dtype, device=device)
    try:
        value = value.expand(batch)
    except RuntimeError:
        raise ValueError(
            f"diameter: expected a number or a tensor broadcastable to {tuple(batch)}, "
            f"got shape {tuple(value.shape)}"
        ) from None
    if not bool((torch.isfinite(value) & (value > 0)).all()):
        raise ValueError("diameter: expected positive finite values")
    return value.reshape(-1)


def _point_features(x: Tensor, y: Tensor, valid: Tensor) -> Tensor:
    """Per-point features p, shape (B, 18, N), with ||s R x + t - y||^2 = h(s, R, t) . p.

    ``x`` and ``y`` are centred points as rows, shape (B, 3, N), zero at invalid points, which
    get an infinite |y|^2 so that no hypothesis counts them as inliers and no mask pass
    over the residuals is needed.
    """
    n_instances, _, n_points = x.shape
    features = torch.empty((n_instances, 18, n_points), dtype=x.dtype, device=x.device)
    torch.sum(x * x, -2, out=features[:, 0])
    torch.sum(y * y, -2, out=features[:, 1])
    features[:, 1].masked_fill_(~valid, math.inf)
    features[:, 2] = 1.0
    features[:, 3:6] = x
    features[:, 6:9] = y
    for row in range(3):
        # Rows 9 + 3 i + j hold y_i x_j (row-major y x^T), written as contiguous blocks.
        torch.mul(y[:, row : row + 1], x, out=features[:, 9 + 3 * row : 12 + 3 * row])
    return features


def _coefficient_rows(scale: Tensor, R: Tensor, t: Tensor) -> Tensor:
    """The hypothesis side h of :func:`_point_features`, one column per pose, shape (18, S).

    ``scale`` is (S,), ``R`` (3, 3, S) and ``t`` (3, S): poses stored as rows, so that every
    product below is one contiguous elementwise operation over all S hypotheses.
    """
    # ||s R x + t - y||^2 = s^2 |x|^2 + |y|^2 + |t|^2 + 2 s (R^T t).x - 2 t.y - 2 s <R, y x^T>.
    rotated_t = (R * t.unsqueeze(1)).sum(0)
    return torch.cat(
        [
            (scale * scale)[None],
            torch.ones_like(scale)[None],
            (t * t).sum(0, keepdim=True),
            2 * scale * rotated_t,
            -2 * t,
            -2 * scale * R.reshape(9, -1),
        ],
    )


def _sample_positions(counts: Tensor, hypotheses: int, generator: torch.Generator | None) -> Tensor:
    """``SAMPLE_SIZE`` distinct positions in [0, counts) per hypothesis, shape (A, H, 5).

    Floyd's algorithm, vectorised over instances and hypotheses: step j draws r in [0, n - 5 + j]
    and takes n - 5 + j instead when r is already chosen, which yields a uniform random subset.
    """
    u = torch.rand(
        (counts.shape[0], hypotheses, SAMPLE_SIZE),
        generator=generator,
        dtype=torch.float64,
        device=counts.device,
    )
    chosen = torch.empty(u.shape, dtype=torch.long, device=counts.device)
    for step in range(SAMPLE_SIZE):
        upper = (counts - SAMPLE_SIZE + step).unsqueeze(-1)  # inclusive bound, (A, 1)
        draw = torch.minimum((u[..., step] * (upper + 1)).long(), upper)
        taken = (chosen[..., :step] == draw.unsqueeze(-1)).any(-1)
        chosen[..., step] = torch.where(taken, upper, draw)
    return chosen


def _required_iterations(inlier_ratio: Tensor, confidence: float, max_iterations: int) -> Tensor:
    """Hypotheses needed to draw one all-inlier sample with probability ``confidence``."""
    p_good = inlier_ratio.double().clamp(0.0, 1.0) ** SAMPLE_SIZE
    needed = math.log(1.0 - confidence) / torch.log1p(-p_good.clamp(max=1.0 - 1e-12))
    needed = torch.where(p_good > 0, needed.ceil(), float(max_iterations))
    return needed.clamp(max=max_iterations).long()


@functools.cache
def _horn_tables(device: torch.device) -> tuple[Tensor, Tensor, Tensor]:
    """Constant tables of :func:`_horn_rotations` on ``device``.

    Returns the linear map (16, 9) from the row-major entries of M = sum y x^T to Horn's
    symmetric matrix N(M) (quaternions (w, x, y, z)); for each of the 16 entries of a 4x4 matrix,
    the flat indices of its 3x3 minor (144,); and the cofactor signs (16, 1).
    """

    # Horn (1987) writes N from S = M^T, S_ab = sum x_a y_b; tr(R(q)^T M) = q^T N q.
    def entry(a: int, b: int) -> int:
        return 3 * b + a  # S_ab = M_ba

    x, y, z = 0, 1, 2
    upper = {
        (0, 0): [(x, x, 1), (y, y, 1), (z, z, 1)],
        (0, 1): [(y, z, 1), (z, y, -1)],
        (0, 2): [(z, x, 1), (x, z, -1)],
        (0, 3): [(x, y, 1), (y, x, -1)],
        (1, 1): [(x, x, 1), (y, y, -1), (z, z, -1)],
        (1, 2): [(x, y, 1), (y, x, 1)],
        (1, 3): [(z, x, 1), (x, z, 1)],
        (2, 2): [(x, x, -1), (y, y, 1), (z, z, -1)],
        (2, 3): [(y, z, 1), (z, y, 1)],
        (3, 3): [(x, x, -1), (y, y, -1), (z, z, 1)],
    }
    horn = torch.zeros(16, 9, dtype=torch.float64)
    for (row, column), terms in upper.items():
        for a, b, sign in terms:
            horn[4 * row + column, entry(a, b)] += sign
            if row != column:
                horn[4 * column + row, entry(a, b)] += sign
    minors, signs = [], []
    for row in range(4):
        for column in range(4):
            rows = [r for r in range(4) if r != row]
            columns = [c for c in range(4) if c != column]
            minors += [4 * r + c for r in rows for c in columns]
            signs.append((-1.0) ** (row + column))
    return (
        horn.to(device),
        torch.tensor(minors, device=device),
        torch.tensor(signs, dtype=torch.float64, device=device).unsqueeze(-1),
    )


def _determinant_rows(m: Tensor) -> Tensor:
    """Determinants of 3x3 matrices stored as rows: m (9, ...) row-major entries -> (...)."""
    a, b, c, d, e, f, g, h, i = m
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)


def _horn_rotations(cross: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """The rotations maximising <R, M> for many 3x3 matrices at once, in closed form.

    The same solution as :func:`roma.special_procrustes` (the determinant-corrected SVD
    solution), computed without a per-matrix LAPACK call, which is what makes a batch of a few
    thousand minimal-sample fits cheap: Horn's quaternion q is the eigenvector of the largest
    eigenvalue of the 4x4 matrix N(M). That eigenvalue is s1 + s2 + sign(det M) s3 in the
    singular values of M, which follow from the trigonometric solution of the characteristic
    cubic of M^T M (Smith 1961), with s2 and s3 from s2^2 + s3^2 = |M|^2 - s1^2 and
    s2 s3 = |det M| / s1 so that small singular values stay accurate. The eigenvector is a
    column of the adjugate of N - lambda I (of rank one), the column of the largest diagonal
    entry.

    Args:
        cross: matrices M as rows, shape (3, 3, S), float64.

    Returns:
        - R: rotations as rows, shape (3, 3, S).
        - value: the maximum <R, M>, shape (S,).
        - ambiguous: True where the largest eigenvalue is (nearly) repeated, so that the
          adjugate does not determine q (the optimal rotation is not unique, or nearly so),
          shape (S,).
    """
    horn, minors, signs = _horn_tables(cross.device)
    entries = cross.reshape(9, -1)
    size = entries.shape[-1]
    norm = (entries * entries).sum(0).sqrt()
    m = entries / norm
    determinant = _determinant_rows(m)
    m3 = m.view(3, 3, size)
    # K = M^T M - I / 3 for |M| = 1: its eigenvalues are s_i^2 - 1/3.
    shifted = (m3.unsqueeze(2) * m3.unsqueeze(1)).sum(0).reshape(9, size)
    shifted[0::4] -= 1.0 / 3.0
    p = (shifted * shifted).sum(0) / 6.0
    ratio = (_determinant_rows(shifted) / (2.0 * p**1.5).clamp_min(1e-300)).clamp(-1.0, 1.0)
    s1 = (1.0 / 3.0 + 2.0 * p.sqrt() * torch.cos(torch.acos(ratio) / 3.0)).sqrt()
    signed_product = determinant / s1  # s2 * sign(det) * s3
    rest = (1.0 - s1 * s1).clamp_min(2.0 * signed_product.abs())  # s2^2 + s3^2
    eigenvalue = s1 + (rest + 2.0 * signed_product).sqrt()

    shifted_horn = horn @ m
    shifted_horn[0::5] -= eigenvalue
    cofactors = _determinant_rows(shifted_horn[minors].view(16, 9, size).transpose(0, 1)) * signs
    largest, column = cofactors[0::5].abs().max(0)
    rows = 4 * column + torch.arange(4, device=cross.device).unsqueeze(-1)
    q = torch.gather(cofactors, 0, rows)
    q = q / (q * q).sum(0).sqrt()
    # <R(q), M> = q^T N(M) q = <horn^T vec(q q^T), vec(M)> for every M, so R(q) = horn^T vec(q q^T).
    R = (horn.T @ (q.unsqueeze(1) * q.unsqueeze(0)).view(16, size)).view(3, 3, size)
    # The largest diagonal entry of the adjugate is at least a quarter of the product of the
    # three gaps between the top eigenvalue and the others (|M| = 1).
    return R, eigenvalue * norm, ~(largest >= _AMBIGUITY_TOLERANCE)


def _similarity_from_moments(
    src_mean: Tensor,
    dst_mean: Tensor,
    src_covariance: Tensor,
    dst_covariance: Tensor,
    cross: Tensor,
    with_scale: bool,
    check_dtype: torch.dtype,
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Umeyama's similarity from the moments of S point sets, given as rows (float64).

    The fit and degeneracy rules of :func:`posenet.geometry.procrustes.umeyama_with_validity`
    (coincident or collinear src or dst, judged at the precision of ``check_dtype``), with the
    rotation from :func:`_horn_rotations` and roma's SVD-based solver where that is ambiguous.

    Args:
        src_mean, dst_mean: weighted means, shape (3, S).
        src_covariance, dst_covariance: weighted covariances, shape (3, 3, S).
        cross: weighted cross-covariance, mean of (y - dst_mean)(x - src_mean)^T, (3, 3, S).
        with_scale: fit the scale; False gives scale 1.
        check_dtype: the precision the degeneracy thresholds assume.

    Returns:
        scale (S,), R (3, 3, S), t (3, S), valid (S,); poses are meaningless where not valid.
    """
    valid = torch.ones(src_mean.shape[-1], dtype=torch.bool, device=src_mean.device)
    for mean, covariance in ((src_mean, src_covariance), (dst_mean, dst_covariance)):
        covariance = covariance.permute(2, 0, 1)
        second_moment = covariance.diagonal(dim1=-2, dim2=-1).sum(-1) + (mean * mean).sum(0)
        coincident, collinear = _degenerate_spread(
            covariance.to(check_dtype), second_moment.to(check_dtype)
        )
        valid &= ~(coincident | collinear)
    R, value, ambiguous = _horn_rotations(cross)
    ambiguous &= valid
    if bool(ambiguous.any()):
        columns = torch.nonzero(ambiguous).squeeze(-1)
        fallback = roma.special_procrustes(cross[:, :, columns].permute(2, 0, 1)).permute(1, 2, 0)
        R[:, :, columns] = fallback
        value[columns] = (fallback * cross[:, :, columns]).sum((0, 1))
    if with_scale:
        variance = src_covariance[0, 0] + src_covariance[1, 1] + src_covariance[2, 2]
        scale = value / variance.clamp_min(torch.finfo(variance.dtype).tiny)
    else:
        scale = torch.ones_like(value)
    t = dst_mean - scale * (R * src_mean.unsqueeze(0)).sum(1)
    return scale, R, t, valid


def _sample_fits(
    sample_src: Tensor, sample_dst: Tensor, with_scale: bool
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Umeyama fits of S minimal samples given as rows, src and dst (5, 3, S) float32.

    Solved in float64, with degeneracy judged at float32 precision as the samples are float32.
    Returns scale (S,), R (3, 3, S), t (3, S) and valid (S,).
    """
    src, dst = sample_src.double(), sample_dst.double()
    src_mean, dst_mean = src.mean(0), dst.mean(0)
    x, y = src - src_mean, dst - dst_mean

    def covariance(a: Tensor, b: Tensor) -> Tensor:
        return (a.unsqueeze(2) * b.unsqueeze(1)).mean(0)  # (3, 3, S): mean of a b^T

    return _similarity_from_moments(
        src_mean,
        dst_mean,
        covariance(x, x),
        covariance(y, y),
        covariance(y, x),
        with_scale,
        sample_src.dtype,
    )


def _inlier_refit(
    points: Tensor, inliers: Tensor, with_scale: bool
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Umeyama on the inliers of each instance: points (B, 6, N) as rows (src over dst),
    inliers (B, N) bool.

    The moments come from one pass and one matrix product over the points, in their dtype (the
    points are centred on their centroid, so the raw second moments lose little to
    cancellation), and the fit from :func:`_similarity_from_moments`. Returns scale (B,),
    R (B, 3, 3), t (B, 3) and valid (B,) in that dtype, NaN where not valid (fewer than 3
    inliers, or coincident or collinear ones).
    """
    dtype = points.dtype
    weights = inliers.to(dtype)
    weighted = points * (weights / weights.sum(-1, keepdim=True).clamp_min(1)).unsqueeze(-2)
    mean = weighted.sum(-1)  # (B, 6)
    moments = torch.bmm(weighted, points.transpose(-1, -2))
    moments -= mean.unsqueeze(-1) * mean.unsqueeze(-2)
    rows = moments.double().permute(1, 2, 0)  # (6, 6, B)
    mean = mean.double().transpose(0, 1)
    scale, R, t, valid = _similarity_from_moments(
        mean[:3], mean[3:], rows[:3, :3], rows[3:, 3:], rows[3:, :3], with_scale, dtype
    )
    valid &= inliers.sum(-1) >= MIN_POINTS
    nan = torch.tensor(math.nan, dtype=dtype, device=points.device)
    return (
        torch.where(valid, scale.to(dtype), nan),
        torch.where(valid[:, None, None], R.permute(2, 0, 1).to(dtype), nan),
        torch.where(valid[:, None], t.transpose(0, 1).to(dtype), nan),
        valid,
    )


def _score(
    coefficients: Tensor, features: Tensor, active: Tensor | None, squared_limit: Tensor
) -> tuple[Tensor, Tensor]:
    """Inlier counts and truncated squared residual sums of every hypothesis, shapes (A, H).

    Args:
        coefficients: hypotheses, shape (A, H, 18).
        features: point features of all instances, shape (B, 18, N).
        active: the A instances of ``features`` the hypotheses belong to, or None for all B.
        squared_limit: squared inlier threshold of every hypothesis, shape (A, H).
    """
    n_active, hypotheses, _ = coefficients.shape
    n_points = features.shape[-1]
    # Blocks of instances whose (H, N) residuals stay in a core's cache on the CPU: the four
    # passes over them (product, comparison, minimum, sums) then cost about half as much as over
    # one residual tensor in memory. On a GPU one block keeps the launches few.
    if features.device.type == "cpu":
        block = max(1, _CPU_BLOCK_ELEMENTS // (hypotheses * n_points))
    else:
        block = n_active
    block = min(block, n_active)
    # Counts summed as floats are exact below 2^24 points.
    count_dtype = torch.float32 if n_points < 1 << 24 else torch.float64
    squared = features.new_empty((block, hypotheses, n_points))
    below = torch.empty_like(squared)
    count = features.new_empty((n_active, hypotheses), dtype=count_dtype)
    truncated = features.new_empty((n_active, hypotheses))
    for start in range(0, n_active, block):
        stop = min(start + block, n_active)
        rows = slice(0, stop - start)
        if active is None:
            block_features = features[start:stop]
        else:
            block_features = features.index_select(0, active[start:stop])
        torch.bmm(coefficients[start:stop], block_features, out=squared[rows])
        bound = squared_limit[start:stop].unsqueeze(-1)
        torch.lt(squared[rows], bound, out=below[rows])
        torch.sum(below[rows], -1, dtype=count_dtype, out=count[start:stop])
        # sum(min(r^2, l^2)) = inlier residuals + l^2 per other point (invalid points have
        # r^2 = inf): one pass where a masked sum needs two.
        torch.minimum(squared[rows], bound, out=squared[rows])
        torch.sum(squared[rows], -1, out=truncated[start:stop])
    residual = truncated - (n_points - count).to(truncated.dtype) * squared_limit
    return count.to(torch.int32), residual


def ransac_umeyama(
    src: Tensor,
    dst: Tensor,
    mask: Tensor | None = None,
    with_scale: bool = True,
    *,
    threshold: float = 0.1,
    diameter: float | Tensor | None = None,
    confidence: float = 0.99,
    max_iterations: int = 128,
    min_inlier_ratio: float = 0.1,
    chunk_size: int = 32,
    legacy: bool = False,
    generator: torch.Generator | None = None,
    seed: int | None = None,
) -> RansacResult:
    """Fit ``dst ~ scale * R @ src + t`` robustly, for a batch of instances at once.

    Each hypothesis is a Umeyama fit to 5 distinct valid points drawn uniformly. A point is an
    inlier of hypothesis ``(s, R, t)`` when ``||s R src + t - dst|| < threshold * diameter * s``
    (the threshold is relative to the model in ``src`` units, carried to ``dst`` by the
    hypothesis scale). The hypothesis with the most inliers wins; ties go to the lower sum of
    squared inlier residuals. Degenerate samples (collinear or coincident) are rejected
    hypotheses. An instance stops once ``N_hyp >= log(1 - confidence) / log(1 - w^5)``, ``w``
    its best inlier ratio so far, or after ``max_iterations``. Finally Umeyama is refitted on
    the winner's inliers.

    Hypotheses are scored in float32 on centred coordinates (residuals stay accurate to about
    1e-7 of the object size; with TF32 matrix products enabled on a GPU, to about 1e-3 near the
    threshold); the refit runs in the input dtype (at least float32). Instances stop at chunk
    boundaries: ``iterations`` is a multiple of ``chunk_size`` unless ``max_iterations``, or a
    memory cap for very large N, shortens the last chunk.

    Args:
        src: model points (NOCS coordinates minus 0.5, or CAD points), shape (..., N, 3).
        dst: corresponding observed points, shape (..., N, 3).
        mask: valid points, shape (..., N) bool; None means all. Instances may have different
            numbers of valid points; invalid points may hold NaN.
        with_scale: fit the isotropic scale; False fits rigid transforms (scale 1).
        threshold: inlier threshold as a fraction of the model diameter.
        diameter: model diameter in ``src`` units, a number or a tensor of shape (...); None
            estimates it as twice the largest distance of a valid ``src`` point from their
            centroid, as SPD does.
        confidence: probability of drawing at least one all-inlier sample before stopping.
        max_iterations: most hypotheses per instance.
        min_inlier_ratio: success requires at least this inlier ratio.
        chunk_size: hypotheses drawn per instance and step (fewer when N is very large).
        legacy: original NOCS: plain Umeyama on all valid points, all of them inliers.
        generator: random number generator for the samples (on the device of ``src``).
        seed: seed for a fresh generator, an alternative to ``generator``.

    Returns:
        a :class:`RansacResult` with leading dimensions (...).

    Raises:
        ValueError: wrong shapes, dtypes or options, NaN or inf at valid points, both
            ``generator`` and ``seed`` given.

    Example:
        >>> src = torch.rand(2, 500, 3) - 0.5
        >>> result = ransac_umeyama(src, 0.3 * src + 1.0, seed=0)
        >>> result.success.tolist(), [round(s, 3) for s in result.scale.tolist()]
        ([True, True], [0.3, 0.3])
    """
    mask_given = mask is not None
    mask = _check_inputs(src, dst, mask)
    _check_options(threshold, confidence, max_iterations, min_inlier_ratio, chunk_size)
    if generator is not None and seed is not None:
        raise ValueError("generator, seed: expected at most one of them, got both")
    if seed is not None:
        generator = torch.Generator(device=src.device).manual_seed(seed)

    batch, n_points = src.shape[:-2], src.shape[-2]
    dtype = torch.promote_types(torch.promote_types(src.dtype, dst.dtype), torch.float32)
    valid = mask.reshape(-1, n_points)
    src_flat = src.reshape(-1, n_points, 3).to(dtype)
    dst_flat = dst.reshape(-1, n_points, 3).to(dtype)
    if mask_given:
        # Invalid points are zeroed so that they stay finite under weight 0.
        zero = torch.zeros((), dtype=dtype, device=src.device)
        src_flat = torch.where(valid.unsqueeze(-1), src_flat, zero)
        dst_flat = torch.where(valid.unsqueeze(-1), dst_flat, zero)
    counts = valid.sum(-1)
    diameters = None if diameter is None else _diameters(diameter, batch, dtype, src.device)

    with torch.no_grad():
        if legacy:
            scale, R, t, fitted = umeyama_with_validity(
                src_flat, dst_flat, valid.to(dtype), with_scale
            )
            result = RansacResult(
                scale=scale,
                R=R,
                t=t,
                inliers=valid.clone(),
                success=fitted,
                inlier_ratio=(counts > 0).to(dtype),
                iterations=torch.zeros_like(counts),
            )
        else:
            result = _ransac(
                src_flat,
                dst_flat,
                valid,
                counts,
                with_scale,
                threshold,
                diameters,
                confidence,
                max_iterations,
                min_inlier_ratio,
                chunk_size,
                generator,
            )
    return RansacResult(
        scale=result.scale.reshape(batch),
        R=result.R.reshape(*batch, 3, 3),
        t=result.t.reshape(*batch, 3),
        inliers=result.inliers.reshape(*batch, n_points),
        success=result.success.reshape(batch),
        inlier_ratio=result.inlier_ratio.reshape(batch),
        iterations=result.iterations.reshape(batch),
    )


def _ransac(
    src: Tensor,
    dst: Tensor,
    valid: Tensor,
    counts: Tensor,
    with_scale: bool,
    threshold: float,
    diameters: Tensor | None,
    confidence: float,
    max_iterations: int,
    min_inlier_ratio: float,
    chunk_size: int,
    generator: torch.Generator | None,
) -> RansacResult:
    """RANSAC on flattened inputs: src, dst (B, N, 3) zero at invalid points, valid (B, N),
    diameters (B,) or None to estimate them."""
    n_instances, n_points = valid.shape
    device, dtype = src.device, src.dtype
    all_valid = bool(valid.all())
    # Both point sets as rows (B, 6, N): samples, features and the refit's moments are then
    # contiguous slices.
    points = torch.cat([src.transpose(-1, -2), dst.transpose(-1, -2)], dim=-2)
    # Centring keeps the expanded float32 residuals accurate; invalid points stay at zero.
    if all_valid:
        centre = points.mean(-1, keepdim=True)
        points -= centre
    else:
        keep = valid.to(dtype).unsqueeze(-2)
        centre = (points * keep).sum(-1, keepdim=True) / counts.clamp_min(1)[:, None, None]
        points.sub_(centre).mul_(keep)
    src_centre, dst_centre = centre[:, :3, 0], centre[:, 3:, 0]
    if diameters is None:
        # SPD's estimate: twice the largest distance of a valid point from the valid centroid.
        diameters = 2.0 * (points[:, :3] * points[:, :3]).sum(-2).amax(-1).sqrt()

    score = torch.float32
    x, y = points[:, :3].to(score), points[:, 3:].to(score)
    features = _point_features(x, y, valid)
    limit = (threshold * diameters).to(score)
    # Valid points first, so that a position < counts is a valid point.
    order = None if all_valid else torch.argsort((~valid).to(torch.int8), dim=-1, stable=True)

    best_count = torch.full((n_instances,), -1, dtype=torch.int32, device=device)
    best_residual = torch.full((n_instances,), math.inf, dtype=score, device=device)
    best_scale = torch.full((n_instances,), math.nan, dtype=dtype, device=device)
    best_R = torch.full((n_instances, 3, 3), math.nan, dtype=dtype, device=device)
    best_t = torch.full((n_instances, 3), math.nan, dtype=dtype, device=device)
    best_coefficients = torch.full((n_instances, 18), math.nan, dtype=score, device=device)
    needed = torch.where(counts >= SAMPLE_SIZE, max_iterations, 0)
    iterations = torch.zeros(n_instances, dtype=torch.long, device=device)
    done = 0
    while True:
        active = torch.nonzero(needed > done).squeeze(-1)
        n_active = active.numel()
        if n_active == 0:
            break
        everyone = n_active == n_instances
        hypotheses = min(
            chunk_size, max_iterations - done, max(1, _MAX_CHUNK_ELEMENTS // (n_active * n_points))
        )
        positions = _sample_positions(counts[active], hypotheses, generator).reshape(n_active, -1)
        if order is not None:
            positions = torch.gather(order[active], 1, positions)
        gather = positions.unsqueeze(1).expand(-1, 3, -1)
        active_x, active_y = (x, y) if everyone else (x[active], y[active])
        # Samples as rows (5, 3, A * H): the fits are elementwise over all hypotheses.
        samples = [
            torch.gather(points, 2, gather)
            .view(n_active, 3, hypotheses, SAMPLE_SIZE)
            .permute(3, 1, 0, 2)
            .reshape(SAMPLE_SIZE, 3, -1)
            for points in (active_x, active_y)
        ]
        scale, R, t, fitted = _sample_fits(*samples, with_scale)
        coefficients = _coefficient_rows(scale, R, t).to(score).transpose(0, 1)
        coefficients = coefficients.reshape(n_active, hypotheses, 18)
        fitted = fitted.view(n_active, hypotheses)
        hypothesis_limit = limit[active].unsqueeze(-1) * scale.to(score).view(n_active, hypotheses)
        squared_limit = hypothesis_limit**2
        count, residual = _score(
            coefficients, features, None if everyone else active, squared_limit
        )
        count = torch.where(fitted, count, -1)

        top = count.amax(-1, keepdim=True)
        pick = torch.where(count == top, residual, math.inf).argmin(-1, keepdim=True)
        chunk_count = top.squeeze(-1)
        chunk_residual = residual.gather(-1, pick).squeeze(-1)
        better = (chunk_count >= 0) & (
            (chunk_count > best_count[active])
            | ((chunk_count == best_count[active]) & (chunk_residual < best_residual[active]))
        )
        winners = active[better]
        rows = torch.nonzero(better).squeeze(-1)
        chosen = rows * hypotheses + pick.squeeze(-1)[better]  # flat hypothesis index
        best_count[winners] = chunk_count[better]
        best_residual[winners] = chunk_residual[better]
        best_scale[winners] = scale[chosen].to(dtype)
        best_R[winners] = R[:, :, chosen].permute(2, 0, 1).to(dtype)
        best_t[winners] = t[:, chosen].transpose(0, 1).to(dtype)
        best_coefficients[winners] = coefficients.reshape(-1, 18)[chosen]

        done += hypotheses
        iterations[active] = done
        ratio = best_count[active].clamp_min(0) / counts[active]
        needed[active] = torch.minimum(
            needed[active], _required_iterations(ratio, confidence, max_iterations)
        )

    found = best_count >= 0
    # The winner's inliers, from its coefficients (NaN ones, where none was found, give False).
    squared = (best_coefficients.unsqueeze(-2) @ features).squeeze(-2)
    inliers = (squared < ((limit * best_scale.to(score)) ** 2).unsqueeze(-1)) & found.unsqueeze(-1)
    scale, R, t, refitted = _inlier_refit(points, inliers, with_scale)
    # Fall back to the winning hypothesis where the refit is degenerate.
    scale = torch.where(refitted, scale, best_scale)
    R = torch.where(refitted[:, None, None], R, best_R)
    t = torch.where(refitted[:, None], t, best_t)
    # Back from centred coordinates: dst = s R (src - cs) + t + cd.
    t = t + dst_centre - scale.unsqueeze(-1) * (R @ src_centre.unsqueeze(-1)).squeeze(-1)
    inlier_ratio = inliers.sum(-1, dtype=torch.int32) / counts.clamp_min(1)
    success = found & refitted & (inlier_ratio >= min_inlier_ratio)
    return RansacResult(
        scale=scale,
        R=R,
        t=t,
        inliers=inliers,
        success=success,
        inlier_ratio=inlier_ratio.to(dtype),
        iterations=iterations,
    )
