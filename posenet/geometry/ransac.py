"""Robust similarity fitting: RANSAC around Umeyama, batched over instances and hypotheses.

This is the corrected NOCS fitting used by later work (SPD, ECCV 2020): 5-point minimal samples,
an inlier threshold relative to the model diameter and the hypothesis scale, the hypothesis with
the most inliers wins, an adaptive stop at a given confidence, and a final Umeyama refit on the
winner's inliers. ``legacy=True`` gives the original NOCS behaviour instead, whose threshold of a
few metres made every point an inlier: plain Umeyama on all valid points.

All instances of a batch are processed together: hypotheses are drawn in chunks, and each chunk
fits and scores every hypothesis of every still-active instance in a few tensor operations, so
easy instances stop early while hard ones keep drawing.

Convention:
    ``dst ~ scale * R @ src + t`` for row points (see :func:`posenet.geometry.procrustes.umeyama`);
    for NOCS, ``src`` is the predicted NOCS coordinate minus 0.5 and ``dst`` the back-projected
    camera point. Failed instances keep their best estimate with ``success=False`` (NaN where no
    estimate exists); callers must check ``success``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from posenet.geometry.procrustes import umeyama_with_validity

__all__ = ["SAMPLE_SIZE", "RansacResult", "ransac_umeyama"]

SAMPLE_SIZE = 5
"""Points per minimal sample (SPD's choice; 3 is the minimum, 5 is less sensitive to noise)."""

# Upper bound on the residual matrix of one chunk (hypotheses x points, float32): a chunk draws
# fewer hypotheses rather than exceed it.
_MAX_CHUNK_ELEMENTS = 1 << 24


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
    if mask is None:
        mask = torch.ones(src.shape[:-1], dtype=torch.bool, device=src.device)
    elif not isinstance(mask, Tensor) or mask.dtype != torch.bool or mask.shape != src.shape[:-1]:
        given = f"{mask.dtype} {tuple(mask.shape)}" if isinstance(mask, Tensor) else type(mask).__name__
        raise ValueError(f"mask: expected a bool tensor of shape {tuple(src.shape[:-1])}, got {given}")
    for name, value in (("src", src), ("dst", dst)):
        # A finite total proves every value finite; only otherwise look at the valid points.
        if not bool(torch.isfinite(value.sum())) and not bool((torch.isfinite(value).all(-1) | ~mask).all()):
            raise ValueError(f"{name}: expected finite values at valid (mask=True) points, got NaN or inf")
    return mask


def _check_options(
    threshold: float, confidence: float, max_iterations: int, min_inlier_ratio: float, chunk_size: int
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

    ``x`` and ``y`` are centred points in (B, 3, N) layout, zero at invalid points, which get an
    infinite |y|^2 so that no hypothesis counts them as inliers and no mask pass over the
    residuals is needed.
    """
    n_instances, _, n_points = x.shape
    features = torch.empty((n_instances, 18, n_points), dtype=x.dtype, device=x.device)
    features[:, 0] = (x * x).sum(-2)
    features[:, 1] = torch.where(valid, (y * y).sum(-2), math.inf)
    features[:, 2] = 1.0
    features[:, 3:6] = x
    features[:, 6:9] = y
    features[:, 9:].view(n_instances, 3, 3, n_points).copy_(y.unsqueeze(2) * x.unsqueeze(1))
    return features


def _pose_coefficients(scale: Tensor, R: Tensor, t: Tensor) -> Tensor:
    """The hypothesis side h, shape (..., 18), of :func:`_point_features`."""
    # ||s R x + t - y||^2 = s^2 |x|^2 + |y|^2 + |t|^2 + 2 s (R^T t).x - 2 t.y - 2 s <R, y x^T>.
    s = scale.unsqueeze(-1)
    rotated_t = (R.transpose(-1, -2) @ t.unsqueeze(-1)).squeeze(-1)
    return torch.cat(
        [s**2, torch.ones_like(s), (t * t).sum(-1, keepdim=True), 2 * s * rotated_t, -2 * t,
         -2 * s * R.flatten(-2)],
        dim=-1,
    )


def _sample_positions(
    counts: Tensor, hypotheses: int, generator: torch.Generator | None
) -> Tensor:
    """``SAMPLE_SIZE`` distinct positions in [0, counts) per hypothesis, shape (A, H, 5).

    Floyd's algorithm, vectorised over instances and hypotheses: step j draws r in [0, n - 5 + j]
    and takes n - 5 + j instead when r is already chosen, which yields a uniform random subset.
    """
    u = torch.rand(
        (counts.shape[0], hypotheses, SAMPLE_SIZE), generator=generator, dtype=torch.float64,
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
    mask = _check_inputs(src, dst, mask)
    _check_options(threshold, confidence, max_iterations, min_inlier_ratio, chunk_size)
    if generator is not None and seed is not None:
        raise ValueError("generator, seed: expected at most one of them, got both")
    if seed is not None:
        generator = torch.Generator(device=src.device).manual_seed(seed)

    batch, n_points = src.shape[:-2], src.shape[-2]
    dtype = torch.promote_types(torch.promote_types(src.dtype, dst.dtype), torch.float32)
    valid = mask.reshape(-1, n_points)
    zero = torch.zeros((), dtype=dtype, device=src.device)
    # Invalid points are zeroed so that they stay finite under weight 0.
    src_flat = torch.where(valid.unsqueeze(-1), src.reshape(-1, n_points, 3).to(dtype), zero)
    dst_flat = torch.where(valid.unsqueeze(-1), dst.reshape(-1, n_points, 3).to(dtype), zero)
    counts = valid.sum(-1)
    diameters = None if diameter is None else _diameters(diameter, batch, dtype, src.device)

    with torch.no_grad():
        if legacy:
            scale, R, t, fitted = umeyama_with_validity(src_flat, dst_flat, valid.to(dtype), with_scale)
            result = RansacResult(
                scale=scale, R=R, t=t, inliers=valid.clone(), success=fitted,
                inlier_ratio=(counts > 0).to(dtype), iterations=torch.zeros_like(counts),
            )
        else:
            result = _ransac(
                src_flat, dst_flat, valid, counts, with_scale, threshold, diameters,
                confidence, max_iterations, min_inlier_ratio, chunk_size, generator,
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
    keep = valid.to(dtype).unsqueeze(-1)
    share = (keep / counts.clamp_min(1)[:, None, None]).transpose(-1, -2)  # (B, 1, N)
    src_centre, dst_centre = share @ src, share @ dst  # (B, 1, 3)
    # Centring keeps the expanded float32 residuals accurate; invalid points stay at zero.
    src_centred = (src - src_centre) * keep
    dst_centred = (dst - dst_centre) * keep
    src_centre, dst_centre = src_centre.squeeze(-2), dst_centre.squeeze(-2)
    if diameters is None:
        # SPD's estimate: twice the largest distance of a valid point from the valid centroid.
        diameters = 2.0 * src_centred.norm(dim=-1).amax(-1)

    score = torch.float32
    x, y = src_centred.to(score), dst_centred.to(score)
    features = _point_features(x.transpose(-1, -2), y.transpose(-1, -2), valid)
    limit = (threshold * diameters).to(score)
    # Valid points first, so that a position < counts is a valid point.
    order = torch.argsort((~valid).to(torch.int8), dim=-1, stable=True)

    best_count = torch.full((n_instances,), -1, dtype=torch.int32, device=device)
    best_residual = torch.full((n_instances,), math.inf, dtype=score, device=device)
    best_scale = torch.full((n_instances,), math.nan, dtype=score, device=device)
    best_R = torch.full((n_instances, 3, 3), math.nan, dtype=score, device=device)
    best_t = torch.full((n_instances, 3), math.nan, dtype=score, device=device)
    needed = torch.where(counts >= SAMPLE_SIZE, max_iterations, 0)
    iterations = torch.zeros(n_instances, dtype=torch.long, device=device)
    done = 0
    while True:
        active = torch.nonzero(needed > done).squeeze(-1)
        n_active = active.numel()
        if n_active == 0:
            break
        hypotheses = min(
            chunk_size, max_iterations - done, max(1, _MAX_CHUNK_ELEMENTS // (n_active * n_points))
        )
        positions = _sample_positions(counts[active], hypotheses, generator)
        index = torch.gather(order[active], 1, positions.reshape(n_active, -1))
        gather = index.unsqueeze(-1).expand(-1, -1, 3)
        sample_shape = (n_active, hypotheses, SAMPLE_SIZE, 3)
        sample_src = torch.gather(x[active], 1, gather).reshape(sample_shape)
        sample_dst = torch.gather(y[active], 1, gather).reshape(sample_shape)
        scale, R, t, fitted = umeyama_with_validity(
            sample_src, sample_dst, with_scale=with_scale, check_finite=False
        )

        # Most chunks run on every instance; skip the copy then.
        active_features = features if n_active == n_instances else features[active]
        squared = _pose_coefficients(scale, R, t) @ active_features  # (A, H, N)
        squared_limit = (limit[active].unsqueeze(-1) * scale) ** 2  # (A, H)
        bound = squared_limit.unsqueeze(-1)
        count = (squared < bound).sum(-1, dtype=torch.int32)
        # sum(min(r^2, l^2)) = inlier residuals + l^2 per other point (invalid points have
        # r^2 = inf): two passes over the residuals where a masked sum needs three.
        truncated = torch.minimum(squared, bound).sum(-1)
        residual = truncated - (n_points - count) * squared_limit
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
        pick = pick.squeeze(-1)[better]
        rows = torch.nonzero(better).squeeze(-1)
        best_count[winners] = chunk_count[better]
        best_residual[winners] = chunk_residual[better]
        best_scale[winners] = scale[rows, pick]
        best_R[winners] = R[rows, pick]
        best_t[winners] = t[rows, pick]

        done += hypotheses
        iterations[active] = done
        ratio = best_count[active].clamp_min(0) / counts[active]
        needed[active] = torch.minimum(
            needed[active], _required_iterations(ratio, confidence, max_iterations)
        )

    found = best_count >= 0
    # The winner's inliers, from its coefficients (NaN ones, where none was found, give False).
    squared = (_pose_coefficients(best_scale, best_R, best_t).unsqueeze(-2) @ features).squeeze(-2)
    inliers = (squared < ((limit * best_scale) ** 2).unsqueeze(-1)) & found.unsqueeze(-1)
    scale, R, t, refitted = umeyama_with_validity(
        src_centred, dst_centred, inliers.to(dtype), with_scale, check_finite=False
    )
    # Fall back to the winning hypothesis where the refit is degenerate.
    scale = torch.where(refitted, scale, best_scale.to(dtype))
    R = torch.where(refitted[:, None, None], R, best_R.to(dtype))
    t = torch.where(refitted[:, None], t, best_t.to(dtype))
    # Back from centred coordinates: dst = s R (src - cs) + t + cd.
    t = t + dst_centre - scale.unsqueeze(-1) * (R @ src_centre.unsqueeze(-1)).squeeze(-1)
    inlier_ratio = inliers.sum(-1, dtype=torch.int32) / counts.clamp_min(1)
    success = found & refitted & (inlier_ratio >= min_inlier_ratio)
    return RansacResult(
        scale=scale, R=R, t=t, inliers=inliers, success=success,
        inlier_ratio=inlier_ratio.to(dtype), iterations=iterations,
    )
