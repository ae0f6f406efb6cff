"""Claimed estimates for the scoring tests, in the order a results row gives them."""

from __future__ import annotations

import numpy as np

from posenet.inference.estimate import PoseEstimate


def claimed(
    image_id: str,
    key: int,
    score: float,
    R=None,
    t=None,
    size=None,
    *,
    success: bool = True,
    scale: float | None = None,
) -> PoseEstimate:
    """A PoseEstimate of image ``image_id`` claiming object (or class) ``key``; the scale is the
    box diagonal when a box is given (category level), else 1."""
    if not success:
        return PoseEstimate.failure("failed in the test", score=score).claim(image_id, key)
    size = np.full(3, np.nan) if size is None else np.asarray(size, dtype=np.float64)
    if scale is None:
        scale = float(np.linalg.norm(size)) if np.all(np.isfinite(size)) else 1.0
    return PoseEstimate(R=R, t=t, scale=scale, size=size, success=True, score=score).claim(
        image_id, key
    )
