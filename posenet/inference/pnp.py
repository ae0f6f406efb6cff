"""Poses from dense 2D-3D correspondences without depth: PnP-RANSAC (RGB only).

Each output pixel of a crop is a 2D point in the full image (its centre, mapped back through the
crop box: :func:`posenet.inference.crop_correspondences.crop_pixel_centers`) paired with its
predicted object coordinate. ``cv2.solvePnPRansac`` with the full image's intrinsics finds the
pose; its minimal solver is EPnP (``method="epnp"``) or OpenCV's iterative solver
(``"iterative"``), and the winner is refined by Levenberg-Marquardt on its inliers
(``cv2.solvePnPRefineLM``).

Convention:
    OpenCV camera and pixels (the centre of pixel column i is at u = i), no distortion. The pose
    maps object points to the camera, ``x = R p + t``. A failed fit has ``success=False``, a
    reason, and NaN pose values. OpenCV's RANSAC draws from its global generator; each object
    reseeds it (``cv2.setRNGSeed``) so that results are reproducible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from posenet.inference.estimate import PoseEstimate, StageTimings

__all__ = ["PNP_METHODS", "PnpFit", "fit_pnp"]

PNP_METHODS = {"epnp": cv2.SOLVEPNP_EPNP, "iterative": cv2.SOLVEPNP_ITERATIVE}
"""Minimal solvers of the RANSAC loop, by name."""

# EPnP's RANSAC draws 5 points; fewer correspondences cannot even be sampled.
_MIN_POINTS = 6


@dataclass(frozen=True)
class PnpFit:
    """The PnP fit of one object.

    Attributes:
        R: rotation, shape (3, 3), NaN when failed.
        t: translation, metres, shape (3,), NaN when failed.
        success: whether the fit is usable.
        reason: why it failed, None on success.
        inlier_ratio: RANSAC inliers over valid correspondences.
        inliers: inlier mask over the input correspondences, shape (N,) bool.
    """

    R: np.ndarray
    t: np.ndarray
    success: bool
    reason: str | None
    inlier_ratio: float
    inliers: np.ndarray

    def estimate(self, extents: np.ndarray, timings: StageTimings | None = None) -> PoseEstimate:
        """The :class:`PoseEstimate` of this fit, with the model's box size ``extents``."""
        timings = timings or StageTimings()
        if not self.success:
            return PoseEstimate.failure(
                self.reason or "PnP failed", timings, inlier_ratio=self.inlier_ratio
            )
        return PoseEstimate(
            R=self.R,
            t=self.t,
            scale=1.0,
            size=np.asarray(extents, dtype=np.float64),
            success=True,
            score=self.inlier_ratio,
            inlier_ratio=self.inlier_ratio,
            timings=timings,
        )


def _failure(
    reason: str, count: int, ratio: float = 0.0, inliers: np.ndarray | None = None
) -> PnpFit:
    return PnpFit(
        R=np.full((3, 3), np.nan),
        t=np.full(3, np.nan),
        success=False,
        reason=reason,
        inlier_ratio=ratio,
        inliers=np.zeros(count, dtype=bool) if inliers is None else inliers,
    )


def fit_pnp(
    object_points: np.ndarray,
    image_points: np.ndarray,
    K: np.ndarray,
    valid: np.ndarray | None = None,
    *,
    method: str = "epnp",
    reprojection_error: float = 2.0,
    max_iterations: int = 200,
    confidence: float = 0.99,
    min_inlier_ratio: float = 0.1,
    refine: bool = True,
    seed: int = 0,
) -> PnpFit:
    """PnP-RANSAC on one object's 2D-3D correspondences.

    Args:
        object_points: predicted object coordinates, metres, shape (N, 3).
        image_points: their pixel positions in the full image, shape (N, 2).
        K: the full image's intrinsics, shape (3, 3).
        valid: usable correspondences (the predicted mask), shape (N,) bool; None means all.
        method: ``"epnp"`` or ``"iterative"``, the minimal solver of the RANSAC loop.
        reprojection_error: RANSAC inlier threshold, pixels of the full image.
        max_iterations: RANSAC iterations.
        confidence: RANSAC confidence.
        min_inlier_ratio: a fit with fewer inliers (over valid correspondences) fails.
        refine: refine the winner on its inliers with Levenberg-Marquardt.
        seed: seed of OpenCV's random generator for this call.

    Returns:
        the fit.

    Raises:
        ValueError: wrong shapes, an unknown method, bad options or intrinsics.
    """
    if method not in PNP_METHODS:
        raise ValueError(
            f"method: unknown PnP method {method!r}; expected one of {list(PNP_METHODS)}"
        )
    object_points = np.asarray(object_points, dtype=np.float64)
    image_points = np.asarray(image_points, dtype=np.float64)
    if object_points.ndim != 2 or object_points.shape[1] != 3:
        raise ValueError(f"object_points: expected shape (N, 3), got {object_points.shape}")
    count = object_points.shape[0]
    if image_points.shape != (count, 2):
        raise ValueError(f"image_points: expected shape ({count}, 2), got {image_points.shape}")
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(
            f"K: expected finite (3, 3) intrinsics with positive focal lengths, got {K.tolist()}"
        )
    valid = np.ones(count, dtype=bool) if valid is None else np.asarray(valid)
    if valid.shape != (count,) or valid.dtype != bool:
        raise ValueError(
            f"valid: expected a bool array of shape ({count},), got {valid.dtype} {valid.shape}"
        )
    if not (math.isfinite(reprojection_error) and reprojection_error > 0):
        raise ValueError(
            f"reprojection_error: expected a positive number of pixels, got {reprojection_error!r}"
        )
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence: expected a value in (0, 1), got {confidence!r}")
    if (
        isinstance(max_iterations, bool)
        or not isinstance(max_iterations, int)
        or max_iterations < 1
    ):
        raise ValueError(f"max_iterations: expected a positive integer, got {max_iterations!r}")
    if not 0.0 <= min_inlier_ratio <= 1.0:
        raise ValueError(f"min_inlier_ratio: expected a value in [0, 1], got {min_inlier_ratio!r}")

    usable = valid & np.isfinite(object_points).all(1) & np.isfinite(image_points).all(1)
    index = np.flatnonzero(usable)
    if index.size < _MIN_POINTS:
        return _failure(f"too few valid correspondences ({index.size} < {_MIN_POINTS})", count)
    obj, img = object_points[index], image_points[index]
    cv2.setRNGSeed(int(seed))
    try:
        found, rvec, tvec, inlier_index = cv2.solvePnPRansac(
            obj,
            img,
            K,
            None,
            iterationsCount=max_iterations,
            reprojectionError=float(reprojection_error),
            confidence=float(confidence),
            flags=PNP_METHODS[method],
        )
    except cv2.error as error:
        return _failure(f"cv2.solvePnPRansac failed: {error.msg}", count)
    if not found or inlier_index is None:
        return _failure("PnP-RANSAC found no pose", count)
    inlier_index = inlier_index.reshape(-1)
    inliers = np.zeros(count, dtype=bool)
    inliers[index[inlier_index]] = True
    ratio = inlier_index.size / index.size
    if ratio < min_inlier_ratio or inlier_index.size < 4:
        return _failure(
            f"inlier ratio {ratio:.3f} below min_inlier_ratio {min_inlier_ratio}",
            count,
            ratio,
            inliers,
        )
    if refine:
        rvec, tvec = cv2.solvePnPRefineLM(obj[inlier_index], img[inlier_index], K, None, rvec, tvec)
    R, _ = cv2.Rodrigues(rvec)
    t = tvec.reshape(3)
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
        return _failure("PnP returned a non-finite pose", count, ratio, inliers)
    if t[2] <= 0:
        return _failure(
            f"PnP put the object behind the camera (t_z = {t[2]:.3g} m)", count, ratio, inliers
        )
    return PnpFit(R=R, t=t, success=True, reason=None, inlier_ratio=float(ratio), inliers=inliers)
