"""The result of estimating one object's pose: pose, scale, box size, success and timings.

Every fitting path of :mod:`posenet.inference` (RANSAC-Umeyama on dense correspondences, PnP,
direct regression, ICP refinement) returns one :class:`PoseEstimate` per object, and the same type
goes on to scoring (:mod:`posenet.evaluation`), grasp planning and the results files: the BOP row
(:meth:`posenet.metrics.bop.BopResult.from_estimate`) and the NOCS prediction
(:meth:`posenet.metrics.nocs_map.NocsPrediction.from_estimate`) are adapters of it. The
evaluation names what an estimate claims with :meth:`PoseEstimate.claim` (the image and the
object: ``obj_id`` at instance level, the NOCS class id at category level).

Convention:
    Instance level: ``(R, t)`` maps a CAD-frame point ``p`` to the camera as ``x = R p + t`` and
    ``scale`` is 1. Category level (NOCS): ``x = scale * R q + t`` with ``q = nocs - 0.5``, so
    ``t`` is the centre of the object's bounding box in the camera frame and ``scale`` its
    diagonal in metres. ``size`` is the full box side lengths along the object axes, metres
    (NaN when unknown: a BOP results file has no box).
    A failed estimate has ``success=False``, a ``failure_reason``, and NaN in ``R``, ``t``,
    ``scale`` and ``size``: it is never an identity pose, and every metric counts it as a miss
    (NOCS mAP ranks it by its ``score`` as a false positive).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

__all__ = ["STAGES", "PoseEstimate", "StageTimings"]

STAGES = ("network", "fitting", "refinement")
"""The timed stages of an estimate, in pipeline order."""


@dataclass(frozen=True)
class StageTimings:
    """Seconds spent per stage on one object.

    When a stage runs on a batch of objects, each object is charged an equal share of the
    batch's time, so that the sum over the objects of an image is the image's time.

    Attributes:
        network: forward pass of the network.
        fitting: pose fitting (RANSAC-Umeyama, PnP, or decoding a direct prediction).
        refinement: ICP refinement (0 when off).
    """

    network: float = 0.0
    fitting: float = 0.0
    refinement: float = 0.0

    def __post_init__(self) -> None:
        for name in STAGES:
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(
                    f"{name}: expected a non-negative finite time in seconds, got {value!r}"
                )

    @property
    def total(self) -> float:
        """The sum of the stages, seconds."""
        return self.network + self.fitting + self.refinement

    def to_dict(self) -> dict[str, float]:
        """Stage name -> seconds, plus ``"total"``."""
        return {**{name: float(getattr(self, name)) for name in STAGES}, "total": self.total}


def _nan_array(shape: tuple[int, ...]) -> np.ndarray:
    return np.full(shape, np.nan)


@dataclass(frozen=True)
class PoseEstimate:
    """One object's estimated pose (see the module's convention).

    Attributes:
        R: rotation, shape (3, 3); NaN when failed.
        t: translation, metres, shape (3,); NaN when failed.
        scale: NOCS scale (box diagonal, metres) at category level, 1 at instance level; NaN
            when failed.
        size: full box side lengths along the object axes, metres, shape (3,); NaN when failed
            or unknown.
        success: whether the estimate is usable.
        failure_reason: why it failed (None on success).
        score: confidence used to rank estimates (the RANSAC or PnP inlier ratio, or 1 for a
            direct prediction); 0 for a failed fit, the detection's score for a failure read
            from a results file.
        inlier_ratio: share of the correspondences that the fit kept, or None (direct).
        refined: whether ICP refinement was applied and accepted.
        refinement_note: why refinement was not accepted, or None.
        timings: seconds per stage.
        image_id: the image the estimate belongs to (None until the evaluation names it).
        key: the object it claims: ``obj_id`` (instance level) or NOCS class id (category
            level); None until the evaluation names it.
        image_time: seconds spent on the whole image (BOP's ``time``, the same for every
            estimate of an image); -1 when unknown.
    """

    R: np.ndarray = field(default_factory=lambda: _nan_array((3, 3)))
    t: np.ndarray = field(default_factory=lambda: _nan_array((3,)))
    scale: float = math.nan
    size: np.ndarray = field(default_factory=lambda: _nan_array((3,)))
    success: bool = False
    failure_reason: str | None = None
    score: float = 0.0
    inlier_ratio: float | None = None
    refined: bool = False
    refinement_note: str | None = None
    timings: StageTimings = field(default_factory=StageTimings)
    image_id: str | None = None
    key: int | None = None
    image_time: float = -1.0

    def __post_init__(self) -> None:
        R = np.asarray(self.R, dtype=np.float64)
        t = np.asarray(self.t, dtype=np.float64).reshape(-1)
        size = np.asarray(self.size, dtype=np.float64).reshape(-1)
        if R.shape != (3, 3):
            raise ValueError(f"R: expected shape (3, 3), got {R.shape}")
        if t.shape != (3,):
            raise ValueError(f"t: expected shape (3,), got {t.shape}")
        if size.shape != (3,):
            raise ValueError(f"size: expected shape (3,), got {size.shape}")
        if self.success:
            if self.failure_reason is not None:
                raise ValueError(
                    f"failure_reason: a successful estimate has none, got {self.failure_reason!r}"
                )
            values = np.concatenate([R.reshape(-1), t, [self.scale]])
            if not np.all(np.isfinite(values)):
                raise ValueError(
                    "R, t, scale: a successful estimate needs finite values, got NaN or inf"
                )
            known_size = bool(np.all(np.isfinite(size)))
            if not (known_size or np.all(np.isnan(size))):
                raise ValueError(
                    "size: expected three finite side lengths or NaN (unknown), got "
                    f"{size.tolist()}"
                )
            if not (self.scale > 0 and (not known_size or np.all(size > 0))):
                raise ValueError(
                    f"scale, size: expected positive values, got {self.scale} and {size.tolist()}"
                )
        else:
            if not self.failure_reason:
                raise ValueError("failure_reason: a failed estimate must say why it failed")
            # A failed fit carries no pose at all, so that nothing downstream can score one.
            R, t, size = _nan_array((3, 3)), _nan_array((3,)), _nan_array((3,))
            object.__setattr__(self, "scale", math.nan)
            object.__setattr__(self, "refined", False)
        if not math.isfinite(float(self.score)):
            raise ValueError(f"score: expected a finite confidence, got {self.score!r}")
        if not math.isfinite(float(self.image_time)):
            raise ValueError(f"image_time: expected finite seconds or -1, got {self.image_time!r}")
        if self.key is not None:
            object.__setattr__(self, "key", int(self.key))
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "size", size)
        object.__setattr__(self, "scale", float(self.scale))
        object.__setattr__(self, "score", float(self.score))

    @classmethod
    def failure(
        cls,
        reason: str,
        timings: StageTimings | None = None,
        inlier_ratio: float | None = None,
        score: float = 0.0,
    ) -> PoseEstimate:
        """A failed estimate with its reason (and, from a results file, its detection score)."""
        return cls(
            success=False,
            failure_reason=reason,
            timings=timings or StageTimings(),
            inlier_ratio=inlier_ratio,
            score=score,
        )

    def claim(self, image_id: str, key: int, image_time: float | None = None) -> PoseEstimate:
        """A copy that names its image and object (see the attributes), and the image's time."""
        return replace(
            self,
            image_id=str(image_id),
            key=int(key),
            image_time=self.image_time if image_time is None else float(image_time),
        )

    @property
    def transform(self) -> np.ndarray:
        """The 4x4 pose ``[scale R, t; 0 1]`` (NaN when failed)."""
        T = np.eye(4)
        T[:3, :3] = self.scale * self.R
        T[:3, 3] = self.t
        return T

    def with_timings(self, timings: StageTimings) -> PoseEstimate:
        """A copy with other timings."""
        return replace(self, timings=timings)
