"""Poses from dense 3D-3D correspondences: RANSAC-Umeyama fits of predicted coordinates to depth.

Two fits, batched over the objects of a batch (one :func:`posenet.geometry.ransac.ransac_umeyama`
call for all of them):

- :func:`fit_nocs_similarity` (category level, NOCS): the similarity ``x = s R (nocs - 0.5) + t``
  between predicted NOCS coordinates and back-projected camera points, and the per-axis box size
  from the extent of the NOCS coordinates (:func:`nocs_box_size`).
- :func:`fit_rigid` (instance level): the rigid ``x = R p + t`` between predicted object
  coordinates in metres (the model's known size is already in them) and camera points.

RANSAC is SPD's corrected version by default: 5-point samples, inlier threshold 0.1 x the model
diameter x the hypothesis scale, adaptive stop, refit on the inliers, failure below 10% inliers.
``legacy_ransac=True`` is the original NOCS fit (plain Umeyama on every point).

Convention:
    Correspondences are rows: ``(..., N, 3)`` source and destination points with an ``(..., N)``
    validity mask. Fitted poses follow :mod:`posenet.inference.estimate`. A failed fit has
    ``success`` False, a reason, and NaN pose values; it is never replaced by an identity.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from posenet.geometry.ransac import SAMPLE_SIZE, RansacResult, ransac_umeyama
from posenet.inference.estimate import PoseEstimate, StageTimings

__all__ = [
    "BOX_SIZE_MODES",
    "DenseFit",
    "fit_nocs_similarity",
    "fit_rigid",
    "flatten_crop_grid",
    "nocs_box_size",
]

BOX_SIZE_MODES = ("percentile", "legacy")
"""How :func:`nocs_box_size` measures the NOCS extent: a robust percentile, or the original max."""


@dataclass(frozen=True)
class DenseFit:
    """Fitted poses of a batch of objects.

    Attributes:
        scale: NOCS scale (similarity) or 1 (rigid), shape (B,); NaN where failed.
        R: rotations, shape (B, 3, 3); NaN where failed.
        t: translations, metres, shape (B, 3); NaN where failed.
        size: box side lengths, metres, shape (B, 3); NaN where failed.
        success: shape (B,) bool.
        reasons: why each fit failed, None where it succeeded, length B.
        inlier_ratio: RANSAC inliers over valid correspondences, shape (B,).
        inliers: the correspondences the refit used, shape (B, N) bool.
    """

    scale: Tensor
    R: Tensor
    t: Tensor
    size: Tensor
    success: Tensor
    reasons: tuple[str | None, ...]
    inlier_ratio: Tensor
    inliers: Tensor

    def estimates(
        self, timings: StageTimings | list[StageTimings] | None = None
    ) -> list[PoseEstimate]:
        """One :class:`PoseEstimate` per object, scored by the inlier ratio.

        Args:
            timings: the same timings for every object, one per object, or None.
        """
        count = int(self.success.shape[0])
        if timings is None or isinstance(timings, StageTimings):
            timings = [timings or StageTimings()] * count
        if len(timings) != count:
            raise ValueError(f"timings: expected {count} entries, got {len(timings)}")
        out = []
        for b in range(count):
            ratio = float(self.inlier_ratio[b])
            if not bool(self.success[b]):
                out.append(
                    PoseEstimate.failure(
                        self.reasons[b] or "fit failed", timings[b], inlier_ratio=ratio
                    )
                )
                continue
            out.append(
                PoseEstimate(
                    R=self.R[b].double().cpu().numpy(),
                    t=self.t[b].double().cpu().numpy(),
                    scale=float(self.scale[b]),
                    size=self.size[b].double().cpu().numpy(),
                    success=True,
                    score=ratio,
                    inlier_ratio=ratio,
                    timings=timings[b],
                )
            )
        return out


def _check_correspondences(src: Tensor, dst: Tensor, valid: Tensor | None, src_name: str) -> Tensor:
    for name, value in ((src_name, src), ("points", dst)):
        if not isinstance(value, Tensor) or not value.is_floating_point():
            raise ValueError(
                f"{name}: expected a floating-point tensor, got {type(value).__name__}"
            )
        if value.dim() != 3 or value.shape[-1] != 3:
            raise ValueError(f"{name}: expected shape (B, N, 3), got {tuple(value.shape)}")
    if src.shape != dst.shape:
        raise ValueError(
            f"{src_name}, points: expected the same shape, got {tuple(src.shape)} and "
            f"{tuple(dst.shape)}"
        )
    if valid is None:
        valid = torch.ones(src.shape[:-1], dtype=torch.bool, device=src.device)
    if not isinstance(valid, Tensor) or valid.dtype != torch.bool or valid.shape != src.shape[:-1]:
        given = (
            f"{valid.dtype} {tuple(valid.shape)}"
            if isinstance(valid, Tensor)
            else type(valid).__name__
        )
        raise ValueError(
            f"valid: expected a bool tensor of shape {tuple(src.shape[:-1])}, got {given}"
        )
    # Non-finite predictions or points are unusable correspondences, not errors of the caller.
    return valid & torch.isfinite(src).all(-1) & torch.isfinite(dst).all(-1)


def _reasons(result: RansacResult, counts: Tensor, min_inlier_ratio: float) -> list[str | None]:
    reasons: list[str | None] = []
    for b in range(counts.shape[0]):
        if bool(result.success[b]):
            reasons.append(None)
        elif int(counts[b]) < SAMPLE_SIZE:
            reasons.append(f"too few valid correspondences ({int(counts[b])} < {SAMPLE_SIZE})")
        elif float(result.inlier_ratio[b]) < min_inlier_ratio:
            reasons.append(
                f"inlier ratio {float(result.inlier_ratio[b]):.3f} below min_inlier_ratio "
                f"{min_inlier_ratio}"
            )
        else:
            reasons.append("degenerate correspondences (coincident or collinear inliers)")
    return reasons


def _run_ransac(
    src: Tensor,
    dst: Tensor,
    valid: Tensor,
    *,
    with_scale: bool,
    diameter: Tensor | float | None,
    threshold: float,
    max_iterations: int,
    min_inlier_ratio: float,
    legacy_ransac: bool,
    seed: int,
) -> tuple[RansacResult, list[str | None]]:
    # Both fits: RANSAC in float64 over every object, and why each failed one failed.
    result = ransac_umeyama(
        src.double(),
        dst.double(),
        valid,
        with_scale=with_scale,
        threshold=threshold,
        diameter=diameter,
        max_iterations=max_iterations,
        min_inlier_ratio=min_inlier_ratio,
        legacy=legacy_ransac,
        seed=seed,
    )
    return result, _reasons(result, valid.sum(-1), min_inlier_ratio)


def nocs_box_size(
    nocs: Tensor, mask: Tensor, scale: Tensor, mode: str = "percentile", percentile: float = 98.0
) -> Tensor:
    """Box side lengths from the extent of NOCS coordinates, metres.

    ``size = 2 * extent(|nocs - 0.5|) * scale`` per axis, where the extent over the masked
    points is the ``percentile``-th percentile (``"percentile"``, robust to a few wild
    predictions; linear interpolation as numpy) or the maximum (``"legacy"``, the original NOCS
    code, where one outlier sets the box).

    Args:
        nocs: NOCS coordinates in [0, 1], shape (B, N, 3).
        mask: the points to measure, shape (B, N) bool.
        scale: the fitted NOCS scale (box diagonal, metres), shape (B,).
        mode: ``"percentile"`` or ``"legacy"``.
        percentile: the percentile in (0, 100] for ``"percentile"``.

    Returns:
        the sizes, shape (B, 3); NaN for objects without masked points.
    """
    if mode not in BOX_SIZE_MODES:
        raise ValueError(f"box_size: unknown mode {mode!r}; expected one of {list(BOX_SIZE_MODES)}")
    if not 0.0 < percentile <= 100.0:
        raise ValueError(f"percentile: expected a value in (0, 100], got {percentile!r}")
    if nocs.dim() != 3 or nocs.shape[-1] != 3 or mask.shape != nocs.shape[:-1]:
        raise ValueError(
            f"nocs, mask: expected shapes (B, N, 3) and (B, N), got {tuple(nocs.shape)} and "
            f"{tuple(mask.shape)}"
        )
    deviation = (nocs.double() - 0.5).abs().masked_fill(~mask.unsqueeze(-1), math.nan)
    if mode == "legacy":
        extent = torch.where(mask.unsqueeze(-1), deviation, -math.inf).amax(1)
        extent = torch.where(mask.any(1, keepdim=True), extent, math.nan)
    else:
        extent = torch.nanquantile(deviation, percentile / 100.0, dim=1)
    return 2.0 * extent * scale.double().unsqueeze(-1)


def fit_nocs_similarity(
    nocs: Tensor,
    points: Tensor,
    valid: Tensor | None = None,
    *,
    box_size: str = "percentile",
    percentile: float = 98.0,
    threshold: float = 0.1,
    max_iterations: int = 128,
    min_inlier_ratio: float = 0.1,
    legacy_ransac: bool = False,
    seed: int = 0,
) -> DenseFit:
    """Category-level poses and box sizes from predicted NOCS maps and depth.

    Args:
        nocs: predicted NOCS coordinates in [0, 1], shape (B, N, 3).
        points: corresponding camera points (back-projected depth), metres, shape (B, N, 3).
        valid: usable correspondences (predicted mask and valid depth), shape (B, N) bool.
        box_size: ``"percentile"`` (default) or ``"legacy"`` (see :func:`nocs_box_size`);
            measured over the RANSAC inliers, or over every valid point with ``"legacy"``.
        percentile: percentile of ``|nocs - 0.5|`` for ``"percentile"``.
        threshold: RANSAC inlier threshold, a fraction of the NOCS diameter (estimated from the
            coordinates as SPD does).
        max_iterations: most RANSAC hypotheses per object.
        min_inlier_ratio: a fit with fewer inliers fails.
        legacy_ransac: the original NOCS fit: plain Umeyama on every valid point.
        seed: seed of the RANSAC samples.

    Returns:
        the fits; ``t`` is the box centre in the camera frame and ``scale`` the box diagonal.

    Example:
        >>> nocs = torch.rand(1, 200, 3)
        >>> fit = fit_nocs_similarity(nocs, 0.3 * (nocs - 0.5) + torch.tensor([0.0, 0.0, 1.0]))
        >>> round(float(fit.scale[0]), 4), bool(fit.success[0])
        (0.3, True)
    """
    if box_size not in BOX_SIZE_MODES:
        raise ValueError(
            f"box_size: unknown mode {box_size!r}; expected one of {list(BOX_SIZE_MODES)}"
        )
    valid = _check_correspondences(nocs, points, valid, "nocs")
    result, reasons = _run_ransac(
        nocs - 0.5,
        points,
        valid,
        with_scale=True,
        diameter=None,
        threshold=threshold,
        max_iterations=max_iterations,
        min_inlier_ratio=min_inlier_ratio,
        legacy_ransac=legacy_ransac,
        seed=seed,
    )
    measured = valid if box_size == "legacy" else result.inliers & valid
    size = nocs_box_size(nocs, measured, result.scale, box_size, percentile)
    success = result.success.clone()
    for b in range(len(reasons)):
        if reasons[b] is not None:
            continue
        if not float(result.scale[b]) > 0:
            reasons[b] = f"non-positive fitted scale {float(result.scale[b]):.3g}"
        elif not bool(torch.isfinite(size[b]).all() and (size[b] > 0).all()):
            reasons[b] = f"degenerate NOCS extent: box size {size[b].tolist()}"
        success[b] = reasons[b] is None
    return _masked_fit(result.scale, result.R, result.t, size, success, reasons, result)


def fit_rigid(
    object_points: Tensor,
    points: Tensor,
    valid: Tensor | None = None,
    *,
    extents: Tensor,
    diameter: Tensor | float | None = None,
    threshold: float = 0.1,
    max_iterations: int = 128,
    min_inlier_ratio: float = 0.1,
    legacy_ransac: bool = False,
    seed: int = 0,
) -> DenseFit:
    """Instance-level rigid poses from predicted object coordinates and depth.

    Args:
        object_points: predicted object-frame coordinates, metres (the model's known size is in
            them), shape (B, N, 3).
        points: corresponding camera points, metres, shape (B, N, 3).
        valid: usable correspondences, shape (B, N) bool.
        extents: the models' bounding-box sizes, metres, shape (B, 3): the estimates' ``size``.
        diameter: model diameters for the inlier threshold, metres, a number or shape (B,);
            None estimates them from the coordinates.
        threshold: RANSAC inlier threshold, a fraction of the diameter.
        max_iterations: most RANSAC hypotheses per object.
        min_inlier_ratio: a fit with fewer inliers fails.
        legacy_ransac: plain Umeyama on every valid point.
        seed: seed of the RANSAC samples.

    Returns:
        the fits, scale 1.
    """
    valid = _check_correspondences(object_points, points, valid, "object_points")
    extents = torch.as_tensor(extents, dtype=torch.float64, device=points.device)
    if extents.shape != (points.shape[0], 3):
        raise ValueError(
            f"extents: expected shape ({points.shape[0]}, 3), got {tuple(extents.shape)}"
        )
    result, reasons = _run_ransac(
        object_points,
        points,
        valid,
        with_scale=False,
        diameter=diameter,
        threshold=threshold,
        max_iterations=max_iterations,
        min_inlier_ratio=min_inlier_ratio,
        legacy_ransac=legacy_ransac,
        seed=seed,
    )
    return _masked_fit(result.scale, result.R, result.t, extents, result.success, reasons, result)


def _masked_fit(scale, R, t, size, success, reasons, result) -> DenseFit:
    nan = torch.tensor(math.nan, dtype=torch.float64, device=R.device)
    success = success.to(R.device)
    return DenseFit(
        scale=torch.where(success, scale.double(), nan),
        R=torch.where(success[:, None, None], R.double(), nan),
        t=torch.where(success[:, None], t.double(), nan),
        size=torch.where(success[:, None], size.double(), nan),
        success=success,
        reasons=tuple(reasons),
        inlier_ratio=result.inlier_ratio.double(),
        inliers=result.inliers,
    )


def flatten_crop_grid(x: Tensor) -> Tensor:
    """A per-pixel map (B, C, L, L) as rows (B, L * L, C), in row-major pixel order."""
    if x.dim() != 4:
        raise ValueError(f"x: expected shape (B, C, L, L), got {tuple(x.shape)}")
    return x.flatten(2).transpose(1, 2)
