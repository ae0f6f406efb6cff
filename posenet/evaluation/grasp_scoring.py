"""Will the grasps work? Grasp success of pose-transferred grasps on the objects' true poses.

For every evaluated target with an associated successful estimate, the model's best ``top_k``
CAD-frame grasps (:func:`posenet.inference.grasp_planning.top_grasps`; in images with a table,
only grasps that clear the plane under the upright model) are planned through the
estimate (:func:`posenet.inference.grasp_planning.plan_grasps`) and executed on the object at its
true pose, as GraspNet-1Billion evaluates: contacts re-cast, ``mu_min`` and collisions with the
object and the support plane recomputed (:func:`posenet.grasp.evaluation.executed_grasp_success`).
The support plane is the image's table (its normal from the scene labels, through the object's
lowest point) when the scene has one.

Numbers per friction ``mu`` of GraspNet's grid:

- success rate: successful grasps over executed grasps;
- Precision@k (GraspNet): successes among the top k over k, a missing grasp (including every
  grasp of a missed or failed object) counting as a failure, averaged over the targets; k = 1
  and k = ``top_k``;
- percent cleared (a scene-level proxy): per image, the share of targets with at least one
  successful grasp, averaged over the images;
- success against the target's rotation error, translation error and ADD(-S) (binned, for plots).

Category level: the grasps come from ``shape_for(target)`` (by default the instance's own model,
normalised through NOCS, so that only the pose and size errors matter) and move through the
similarity pose; grasps whose scaled width exceeds the gripper fail.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from posenet.assets.model import ObjectModel
from posenet.evaluation.scoring import EvaluationImage, TargetObject
from posenet.grasp.collision import SupportPlane
from posenet.grasp.evaluation import (
    executed_grasp_success,
    percent_cleared,
    precision_at_k,
    success_rate_by_error,
)
from posenet.grasp.grasps import Grasps
from posenet.grasp.quality import FRICTION_GRID
from posenet.inference.estimate import PoseEstimate
from posenet.inference.grasp_planning import GraspLibrary, plan_grasps, top_grasps

__all__ = ["GraspEvaluation", "score_grasps"]


@dataclass(frozen=True)
class GraspEvaluation:
    """Grasp outcomes per target.

    Attributes:
        mu_grid: the friction coefficients, (M,).
        top_k: grasps planned per object.
        image_ids: image of each target, (T,).
        success: success of each planned grasp, best first, padded with False, (T, top_k, M).
        executed: grasps planned per target (0 for a miss), (T,).
        rotation_error, translation_error, add_s_error: the target's pose errors (radians,
            metres; inf for a miss), (T,).
        planning_seconds: image id -> seconds spent moving the image's grasps into the camera.
        sources: model name -> ``"annotation"`` or ``"synthesized"``.
        drawn: image id -> [(camera-frame grasps, success at the drawing friction)], for images.
    """

    mu_grid: np.ndarray
    top_k: int
    image_ids: np.ndarray
    success: np.ndarray
    executed: np.ndarray
    rotation_error: np.ndarray
    translation_error: np.ndarray
    add_s_error: np.ndarray
    planning_seconds: dict[str, float]
    sources: dict[str, str]
    drawn: dict[str, list[tuple[Grasps, np.ndarray]]]

    def success_by_error(
        self, errors: np.ndarray, edges: Sequence[float]
    ) -> tuple[np.ndarray, np.ndarray]:
        """Success share of the executed grasps in bins of a per-target error.

        Args:
            errors: one error per target, (T,); misses (inf) are left out.
            edges: increasing bin edges; larger errors fall into the last bin.

        Returns:
            ``(rates, counts)``: (B, M) mean success per bin and friction (NaN for empty bins),
            and the targets per bin, (B,).
        """
        edges = np.asarray(edges, dtype=np.float64)
        rows = (self.executed > 0) & np.isfinite(errors)
        if not rows.any():
            return np.full((edges.size - 1, self.mu_grid.size), np.nan), np.zeros(
                edges.size - 1, dtype=np.int64
            )
        share = self.success[rows].sum(1) / self.executed[rows][:, None]
        return success_rate_by_error(np.clip(errors[rows], edges[0], edges[-1]), share, edges)

    def summary(self) -> dict[str, object]:
        """Rates per friction (lists in ``mu`` order), counts and the error-binned success."""
        executed = int(self.executed.sum())
        totals = self.success.sum(axis=(0, 1))
        success_rate = totals / executed if executed else np.full(self.mu_grid.size, np.nan)
        p1 = np.array([precision_at_k(s, 1) for s in self.success]).reshape(-1, self.mu_grid.size)
        pk = np.array([precision_at_k(s, self.top_k) for s in self.success]).reshape(
            -1, self.mu_grid.size
        )
        any_success = self.success.any(axis=1)  # (T, M)
        cleared = [
            percent_cleared(self.image_ids, any_success[:, m])[1].mean()
            for m in range(self.mu_grid.size)
        ]
        binned = {}
        for name, (errors, edges) in self.error_bins().items():
            rates, counts = self.success_by_error(errors, edges)
            binned[name] = {
                "edges": list(edges),
                "rates": rates.tolist(),
                "counts": counts.tolist(),
            }
        planning = list(self.planning_seconds.values())
        return {
            "mu": self.mu_grid.tolist(),
            "top_k": self.top_k,
            "objects": int(self.image_ids.size),
            "objects_with_grasps": int((self.executed > 0).sum()),
            "success_rate": success_rate.tolist(),
            "precision_at_1": p1.mean(0).tolist(),
            "precision_at_k": pk.mean(0).tolist(),
            "percent_cleared": [float(c) for c in cleared],
            "transfer_ms_per_image": 1000.0 * float(np.mean(planning)) if planning else None,
            "success_by_error": binned,
            "grasp_sources": dict(sorted(self.sources.items())),
        }

    def error_bins(self) -> dict[str, tuple[np.ndarray, list[float]]]:
        """The per-target errors in reporting units and their bin edges: rotation (deg),
        translation (cm) and ADD(-S) (cm)."""
        return {
            "rotation_deg": (np.degrees(self.rotation_error), [0, 1, 2, 5, 10, 20, 45, 180]),
            "translation_cm": (100.0 * self.translation_error, [0, 0.5, 1, 2, 5, 10, 100]),
            "add_s_cm": (100.0 * self.add_s_error, [0, 0.5, 1, 2, 5, 10, 100]),
        }


def _support_plane(
    image: EvaluationImage, target: TargetObject, model: ObjectModel
) -> SupportPlane | None:
    if image.table_normal is None:
        return None
    vertices = np.asarray(model.mesh.vertices) @ target.R.T + target.t
    return SupportPlane.below(vertices, up=image.table_normal)


def score_grasps(
    images: Sequence[EvaluationImage],
    estimates: Sequence[PoseEstimate],
    matches: Mapping[str, np.ndarray],
    target_errors: Mapping[str, np.ndarray],
    models: Mapping[int, ObjectModel],
    library: GraspLibrary,
    *,
    level: str = "instance",
    top_k: int = 10,
    mu_grid: Sequence[float] = FRICTION_GRID,
    collision: str = "exact",
    shape_for: Callable[[TargetObject], ObjectModel] | None = None,
    draw_images: Sequence[str] = (),
    draw_mu: float = 0.8,
    timer: Callable[[], float] = time.perf_counter,
) -> GraspEvaluation:
    """Plan and execute grasps for every target (module docstring).

    Args:
        images: the evaluated images.
        estimates: the estimates (CAD poses at instance level, NOCS poses at category level).
        matches: image id -> associated estimate index per target (-1: miss), as
            :func:`posenet.evaluation.scoring.associate` gives it.
        target_errors: ``rotation``, ``translation`` and ``add_s`` errors per target in the
            order of the images' targets, (T,) each (inf for a miss; ADD(-S) may be all inf at
            category level, where it is not computed).
        models: obj_id -> the true instance models.
        library: the CAD-frame grasps.
        level: ``"instance"`` or ``"category"``.
        top_k: grasps planned per object.
        mu_grid: friction coefficients.
        collision: ``"exact"`` or ``"fast"`` collision checks on the true pose.
        shape_for: category level: the model whose grasps a target gets (default: its own).
        draw_images: image ids whose planned grasps are kept for drawing.
        draw_mu: the friction at which drawn grasps are coloured as successes.
        timer: the clock, seconds.

    Returns:
        the outcomes.
    """
    if level not in ("instance", "category"):
        raise ValueError(f"level: expected 'instance' or 'category', got {level!r}")
    if isinstance(top_k, bool) or not isinstance(top_k, int) or top_k < 1:
        raise ValueError(f"top_k: expected a positive integer, got {top_k!r}")
    mu = np.asarray(mu_grid, dtype=np.float64).reshape(-1)
    draw_column = int(np.argmin(np.abs(mu - draw_mu)))
    shape_for = shape_for or (lambda target: models[target.obj_id])
    ranked: dict[tuple[int, bool], Grasps] = {}
    rows = [(image, i, target) for image in images for i, target in enumerate(image.targets)]
    success = np.zeros((len(rows), top_k, mu.size), dtype=bool)
    executed = np.zeros(len(rows), dtype=np.int64)
    planning: dict[str, float] = {image.image_id: 0.0 for image in images}
    sources: dict[str, str] = {}
    drawn: dict[str, list[tuple[Grasps, np.ndarray]]] = {image_id: [] for image_id in draw_images}
    for row, (image, i, target) in enumerate(rows):
        k = int(matches[image.image_id][i])
        if k < 0:
            continue
        estimate = estimates[k]
        shape = shape_for(target) if level == "category" else models[target.obj_id]
        # On a table, objects stand upright on the plane the CAD-frame labels assume.
        on_table = image.table_normal is not None
        if (shape.obj_id, on_table) not in ranked:
            ranked[shape.obj_id, on_table] = top_grasps(
                library.grasps(shape), top_k, use_plane=on_table
            )
            sources[shape.name] = library.source(shape)
        grasps = ranked[shape.obj_id, on_table]
        if len(grasps) == 0:
            continue
        scale = estimate.scale if level == "category" else 1.0
        start = timer()
        planned, fits = plan_grasps(
            grasps, estimate.R, estimate.t, scale=scale, level=level, shape=shape
        )
        planning[image.image_id] += timer() - start
        model = models[target.obj_id]
        outcome = executed_grasp_success(
            model,
            planned,
            target.transform,
            mu,
            plane=_support_plane(image, target, model),
            collision=collision,
        )
        outcome &= fits[:, None]
        success[row, : len(planned)] = outcome
        executed[row] = len(planned)
        if image.image_id in drawn:
            drawn[image.image_id].append((planned, outcome[:, draw_column]))
    return GraspEvaluation(
        mu_grid=mu,
        top_k=top_k,
        image_ids=np.array([image.image_id for image, _, _ in rows]),
        success=success,
        executed=executed,
        rotation_error=np.asarray(target_errors["rotation"], dtype=np.float64),
        translation_error=np.asarray(target_errors["translation"], dtype=np.float64),
        add_s_error=np.asarray(target_errors["add_s"], dtype=np.float64),
        planning_seconds=planning,
        sources=sources,
        drawn=drawn,
    )
