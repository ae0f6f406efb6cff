"""From a trained model and one image's object crops to one :class:`PoseEstimate` per object.

:class:`PoseEstimator` wraps a posenet LightningModule and chooses the fitting its outputs need:

- :class:`~posenet.models.nocs.Nocs` (category level): predicted NOCS map + depth ->
  :func:`~posenet.inference.dense_fitting.fit_nocs_similarity` (scale, rotation, translation and
  box size).
- :class:`~posenet.models.dense_coords.DenseCoords` (instance level): predicted object
  coordinates (metres, through the model's known extents) + depth ->
  :func:`~posenet.inference.dense_fitting.fit_rigid` (``fitting="umeyama"``), or + the crop's
  pixels mapped back to the full image -> :func:`~posenet.inference.pnp.fit_pnp`
  (``fitting="pnp"``, RGB only).
- :class:`~posenet.models.direct_pose.DirectPose`: the predicted pose as it is.

Instance-level fits can be refined by ICP against the depth inside the predicted mask
(``refine="icp"``, :func:`~posenet.inference.refinement.refine_with_icp`). Every stage is timed
(network, fitting, refinement); a stage that runs on the batch charges each object an equal
share, so the objects of an image sum to the image's time. All crops of one call come from the
same image: the fitting reads that image's depth at the crops' pixels, never the labels.

Crops are batches as :func:`posenet.data.crop_dataset.collate_crops` makes them (with
``labels=False``: no ground-truth mask, coordinates or camera points are needed): ``rgb``,
``class_index``, ``K``, ``box_center``, ``box_size``, ``center``, ``extents``, ``diagonal`` and
``obj_id``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import torch
from torch import Tensor

from posenet.assets.model import ObjectModel
from posenet.geometry.camera import depth_to_point_map
from posenet.inference.crop_correspondences import (
    crop_mask_to_image,
    crop_pixel_centers,
    crop_points,
)
from posenet.inference.dense_fitting import (
    BOX_SIZE_MODES,
    fit_nocs_similarity,
    fit_rigid,
    flatten_crop_grid,
)
from posenet.inference.estimate import PoseEstimate, StageTimings
from posenet.inference.pnp import PNP_METHODS, fit_pnp
from posenet.inference.refinement import model_surface_samples, refine_with_icp

__all__ = ["FITTINGS", "MODEL_KINDS", "REFINEMENTS", "PoseEstimator", "model_kind"]

MODEL_KINDS = ("nocs", "coords", "direct")
"""What a model predicts: NOCS maps, instance coordinates, or a pose."""
FITTINGS = ("umeyama", "pnp")
"""Fits of instance coordinates: 3D-3D with depth, or 2D-3D PnP without."""
REFINEMENTS = ("icp", "none")
"""Refinements of instance-level poses."""


def model_kind(model: torch.nn.Module) -> str:
    """``"nocs"``, ``"coords"`` or ``"direct"``: what a posenet pose model predicts, as its
    ``pose_kind`` says (:class:`~posenet.models.dense_correspondence.DenseCorrespondence`,
    :class:`~posenet.models.direct_pose.DirectPose`).

    Raises:
        ValueError: for any other module.
    """
    kind = getattr(model, "pose_kind", None)
    if kind not in MODEL_KINDS:
        raise ValueError(
            "model: expected a posenet pose model (Nocs, DenseCoords, DirectPose, PointPose, "
            "PointNocs or PointCoords), "
            f"got {type(model).__name__}"
        )
    return kind


def _synchronize(device: torch.device) -> None:
    # CUDA kernels run asynchronously: wait for them so that a stage's time is its own.
    if device.type == "cuda":
        torch.cuda.synchronize(device)


class PoseEstimator:
    """Poses of the objects of one image from a trained model (see the module docstring).

    Args:
        model: a :class:`~posenet.models.nocs.Nocs`,
            :class:`~posenet.models.dense_coords.DenseCoords` or
            :class:`~posenet.models.direct_pose.DirectPose` (put in eval mode here).
        fitting: ``"umeyama"`` (depth) or ``"pnp"`` (RGB only) for instance coordinates; NOCS
            always fits a similarity with depth, and a direct model needs no fit.
        refine: ``"icp"`` or ``"none"``; ICP needs an instance-level model with a predicted mask
            (DenseCoords), depth, and ``models``.
        models: obj_id -> :class:`ObjectModel`, the known models (ICP's surface samples).
        box_size: NOCS box size from ``"percentile"`` or ``"legacy"`` (max) extents.
        box_percentile: the percentile of ``"percentile"``.
        mask_threshold: predicted mask probability above which a pixel is used; None takes the
            model's own ``mask_threshold``; a point model, which reads the crop's mask, refuses
            one.
        ransac_threshold: inlier threshold of RANSAC-Umeyama, a fraction of the diameter.
        ransac_iterations: most RANSAC hypotheses per object.
        min_inlier_ratio: RANSAC and PnP fits with fewer inliers fail.
        legacy_ransac: the original NOCS fit (plain Umeyama on every point).
        pnp_method: minimal solver of PnP-RANSAC (``"epnp"`` or ``"iterative"``).
        pnp_reprojection_error: PnP inlier threshold, pixels of the full image.
        pnp_iterations: PnP-RANSAC iterations.
        icp_method: ICP variant (point_to_plane by default).
        icp_distances: ICP's coarse-to-fine correspondence distances, metres.
        icp_iterations: ICP iterations per distance.
        icp_min_fitness: ICP results with a lower final fitness are rejected.
        icp_model_points: surface points sampled per model for ICP.
        icp_max_observed: observed points per object kept for ICP (seeded subsample).
        timer: the clock, seconds (``time.perf_counter``).

    Raises:
        ValueError: an unknown option, or a refinement the model cannot have.
    """

    def __init__(
        self,
        model: torch.nn.Module,
        *,
        fitting: str = "umeyama",
        refine: str = "none",
        models: Mapping[int, ObjectModel] | None = None,
        box_size: str = "percentile",
        box_percentile: float = 98.0,
        mask_threshold: float | None = None,
        ransac_threshold: float = 0.1,
        ransac_iterations: int = 128,
        min_inlier_ratio: float = 0.1,
        legacy_ransac: bool = False,
        pnp_method: str = "epnp",
        pnp_reprojection_error: float = 2.0,
        pnp_iterations: int = 200,
        icp_method: str = "point_to_plane",
        icp_distances: tuple[float, ...] = (0.02, 0.01, 0.005),
        icp_iterations: int = 30,
        icp_min_fitness: float = 0.3,
        icp_model_points: int = 3000,
        icp_max_observed: int = 2000,
        timer: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.kind = model_kind(model)
        for name, value, valid in (
            ("fitting", fitting, FITTINGS),
            ("refine", refine, REFINEMENTS),
            ("box_size", box_size, BOX_SIZE_MODES),
            ("pnp_method", pnp_method, tuple(PNP_METHODS)),
        ):
            if value not in valid:
                raise ValueError(f"{name}: unknown value {value!r}; expected one of {list(valid)}")
        if refine == "icp":
            if self.kind != "coords":
                why = (
                    "category-level NOCS has no instance model to register"
                    if self.kind == "nocs"
                    else ("a direct model predicts no mask to select the observed depth")
                )
                raise ValueError(
                    f"refine: 'icp' refines instance-coordinate estimates only (DenseCoords, "
                    f"PointCoords); {why}; use refine=none"
                )
            if not models:
                raise ValueError(
                    "models: refine='icp' needs the known object models (obj_id -> ObjectModel)"
                )
        if self.kind == "nocs" and fitting == "pnp":
            raise ValueError(
                "fitting: NOCS fits a similarity to depth; 'pnp' applies to DenseCoords only"
            )
        self.model = model.eval()
        self.fitting = fitting
        self.refine = refine
        self.models = dict(models or {})
        self.box_size = box_size
        self.box_percentile = float(box_percentile)
        hparams = getattr(model, "hparams", {})
        # A point model's mask is the crop's, not a prediction: its logits are +-20, and a
        # threshold would change nothing or, at 1, silently empty the mask.
        self.predicts_mask = self.kind != "direct" and "mask_threshold" in hparams
        if mask_threshold is not None and self.kind != "direct" and not self.predicts_mask:
            raise ValueError(
                f"mask_threshold: {type(model).__name__} predicts no mask (it reads the crop's "
                f"visible mask); leave it null, got {mask_threshold}"
            )
        self.mask_threshold = float(
            mask_threshold if mask_threshold is not None else hparams.get("mask_threshold", 0.5)
        )
        self.ransac = {
            "threshold": float(ransac_threshold),
            "max_iterations": int(ransac_iterations),
            "min_inlier_ratio": float(min_inlier_ratio),
            "legacy_ransac": bool(legacy_ransac),
        }
        self.pnp = {
            "method": pnp_method,
            "reprojection_error": float(pnp_reprojection_error),
            "max_iterations": int(pnp_iterations),
            "min_inlier_ratio": float(min_inlier_ratio),
        }
        self.icp = {
            "method": icp_method,
            "max_correspondence_distances": tuple(float(d) for d in icp_distances),
            "max_iterations": int(icp_iterations),
            "min_fitness": float(icp_min_fitness),
            "max_points": int(icp_max_observed),
        }
        self.icp_model_points = int(icp_model_points)
        self.timer = timer
        # Sampled once here, so that no image is charged for a model's first appearance.
        self._surfaces = (
            {
                int(obj_id): model_surface_samples(
                    model.mesh, self.icp_model_points, seed=int(obj_id)
                )
                for obj_id, model in self.models.items()
            }
            if refine == "icp"
            else {}
        )

    @property
    def needs_depth(self) -> bool:
        """Whether :meth:`estimate` needs the image's depth."""
        return (
            self.kind == "nocs"
            or (self.kind == "coords" and self.fitting == "umeyama")
            or self.refine == "icp"
        )

    @property
    def device(self) -> torch.device:
        return next(self.model.parameters()).device

    def settings(self) -> dict[str, Any]:
        """The estimator's options, for result files."""
        return {
            "model": self.kind,
            "fitting": {"nocs": "umeyama_similarity", "coords": self.fitting, "direct": "none"}[
                self.kind
            ],
            "refine": self.refine,
            "box_size": self.box_size,
            "box_percentile": self.box_percentile,
            "mask_threshold": self.mask_threshold if self.predicts_mask else None,
            "ransac": dict(self.ransac),
            "pnp": dict(self.pnp),
            "icp": {
                **self.icp,
                "max_correspondence_distances": list(self.icp["max_correspondence_distances"]),
            },
        }

    # ------------------------------------------------------------------ the pipeline
    def estimate(
        self, crops: Mapping[str, Tensor], depth: np.ndarray | None = None, seed: int = 0
    ) -> list[PoseEstimate]:
        """Estimate the pose of every crop of one image.

        Args:
            crops: the image's object crops, collated (see the module docstring), batch B.
            depth: the image's depth, metres, shape (H, W) (0 = missing); needed by NOCS, by
                ``fitting="umeyama"`` and by ICP.
            seed: seed of RANSAC, PnP-RANSAC and the ICP subsample for this image.

        Returns:
            B estimates, in crop order.

        Raises:
            ValueError: missing batch keys or a missing depth where it is needed.
        """
        required = ["rgb", "class_index", "K", "box_center", "box_size", "extents", "center"]
        if self.refine == "icp":
            required.append("obj_id")
        missing = [key for key in required if key not in crops]
        if missing:
            raise ValueError(
                f"crops: missing keys {missing}; expected a batch of ObjectCropDataset items"
            )
        count = int(crops["rgb"].shape[0])
        if count == 0:
            return []
        if self.needs_depth:
            if depth is None:
                raise ValueError(
                    f"depth: the {self.kind} model with fitting={self.fitting!r}, "
                    f"refine={self.refine!r} needs depth"
                )
            depth = np.asarray(depth, dtype=np.float32)
            if depth.ndim != 2:
                raise ValueError(f"depth: expected shape (H, W), got {depth.shape}")
        K = crops["K"][0].double().cpu().numpy()
        device = self.device
        batch = {
            key: value.to(device) if isinstance(value, Tensor) else value
            for key, value in crops.items()
        }

        start = self.timer()
        with torch.no_grad():
            outputs = self._network(batch)
        _synchronize(device)
        network = (self.timer() - start) / count

        start = self.timer()
        point_map = depth_to_point_map(depth, K) if depth is not None else None
        estimates, masks = self._fit(batch, outputs, point_map, K, seed)
        fitting = (self.timer() - start) / count

        refinement = 0.0
        if self.refine == "icp":
            start = self.timer()
            estimates = self._refine(batch, estimates, masks, point_map, seed)
            refinement = (self.timer() - start) / count
        timings = StageTimings(network=network, fitting=fitting, refinement=refinement)
        return [estimate.with_timings(timings) for estimate in estimates]

    def _network(self, batch: Mapping[str, Tensor]) -> dict[str, Tensor]:
        if self.kind == "direct":
            R, t, _, _ = self.model.predict_pose(batch)
            return {"R": R, "t": t}
        mask_logits, prediction = self.model.predict(batch)
        normalized = self.model.decode_coordinates(prediction)
        return {"mask": torch.sigmoid(mask_logits) > self.mask_threshold, "normalized": normalized}

    def _fit(
        self,
        batch: Mapping[str, Tensor],
        outputs: Mapping[str, Tensor],
        point_map: np.ndarray | None,
        K: np.ndarray,
        seed: int,
    ) -> tuple[list[PoseEstimate], np.ndarray | None]:
        extents = batch["extents"].double().cpu()
        if self.kind == "direct":
            R, t = outputs["R"].double().cpu().numpy(), outputs["t"].double().cpu().numpy()
            estimates = []
            for b in range(R.shape[0]):
                if np.all(np.isfinite(R[b])) and np.all(np.isfinite(t[b])) and t[b, 2] > 0:
                    estimates.append(
                        PoseEstimate(
                            R=R[b],
                            t=t[b],
                            scale=1.0,
                            size=extents[b].numpy(),
                            success=True,
                            score=1.0,
                        )
                    )
                else:
                    estimates.append(
                        PoseEstimate.failure(
                            "the network predicted a non-finite pose or one behind the camera"
                        )
                    )
            return estimates, None

        mask = outputs["mask"].cpu().numpy()  # (B, L, L)
        normalized = outputs["normalized"]
        size = mask.shape[-1]
        centers = batch["box_center"].double().cpu().numpy()
        sides = batch["box_size"].double().cpu().numpy()
        if self.kind == "nocs":
            source = flatten_crop_grid(normalized.double().cpu())
        else:
            source = flatten_crop_grid(self.model.fit_source(normalized, batch).double().cpu())

        if self.kind == "coords" and self.fitting == "pnp":
            estimates = []
            for b in range(mask.shape[0]):
                pixels = crop_pixel_centers(centers[b], sides[b], size).reshape(-1, 2)
                fit = fit_pnp(
                    source[b].numpy(), pixels, K, mask[b].reshape(-1), seed=seed + b, **self.pnp
                )
                estimates.append(fit.estimate(extents[b].numpy()))
            return estimates, mask

        points, depth_valid = zip(
            *(crop_points(point_map, centers[b], sides[b], size) for b in range(mask.shape[0]))
        )
        points = torch.from_numpy(np.stack(points).reshape(mask.shape[0], -1, 3))
        valid = torch.from_numpy((np.stack(depth_valid) & mask).reshape(mask.shape[0], -1))
        if self.kind == "nocs":
            fit = fit_nocs_similarity(
                source,
                points,
                valid,
                box_size=self.box_size,
                percentile=self.box_percentile,
                seed=seed,
                **self.ransac,
            )
        else:
            diameters = [self._diameter(batch, b) for b in range(mask.shape[0])]
            fit = fit_rigid(
                source,
                points,
                valid,
                extents=extents,
                diameter=torch.tensor(diameters),
                seed=seed,
                **self.ransac,
            )
        return fit.estimates(), mask

    def _diameter(self, batch: Mapping[str, Tensor], b: int) -> float:
        obj_id = int(batch["obj_id"][b]) if "obj_id" in batch else None
        if obj_id in self.models:
            return float(self.models[obj_id].diameter)
        # Without the model, the box diagonal bounds the diameter from above.
        return float(torch.linalg.vector_norm(batch["extents"][b].double()))

    def _surface(self, obj_id: int) -> tuple[np.ndarray, np.ndarray]:
        if obj_id not in self._surfaces:
            raise ValueError(
                f"models: no model for obj_id {obj_id}; known obj_ids {sorted(self.models)}"
            )
        return self._surfaces[obj_id]

    def _refine(
        self,
        batch: Mapping[str, Tensor],
        estimates: list[PoseEstimate],
        masks: np.ndarray,
        point_map: np.ndarray,
        seed: int,
    ) -> list[PoseEstimate]:
        chosen = [b for b, estimate in enumerate(estimates) if estimate.success]
        if not chosen:
            return estimates
        centers = batch["box_center"].double().cpu().numpy()
        sides = batch["box_size"].double().cpu().numpy()
        image_size = point_map.shape[:2]
        observed, surfaces, normals = [], [], []
        for b in chosen:
            in_mask = crop_mask_to_image(masks[b], centers[b], sides[b], image_size) & (
                point_map[..., 2] > 0
            )
            observed.append(point_map[in_mask].astype(np.float64))
            surface, surface_normals = self._surface(int(batch["obj_id"][b]))
            surfaces.append(surface)
            normals.append(surface_normals)
        R = np.stack([estimates[b].R for b in chosen])
        t = np.stack([estimates[b].t for b in chosen])
        result = refine_with_icp(R, t, observed, surfaces, normals, seed=seed, **self.icp)
        out = list(estimates)
        for k, b in enumerate(chosen):
            previous = estimates[b]
            if result.accepted[k]:
                out[b] = PoseEstimate(
                    R=result.R[k],
                    t=result.t[k],
                    scale=1.0,
                    size=previous.size,
                    success=True,
                    score=previous.score,
                    inlier_ratio=previous.inlier_ratio,
                    refined=True,
                )
            else:
                out[b] = PoseEstimate(
                    R=previous.R,
                    t=previous.t,
                    scale=1.0,
                    size=previous.size,
                    success=True,
                    score=previous.score,
                    inlier_ratio=previous.inlier_ratio,
                    refinement_note=result.notes[k],
                )
        return out
