"""Grasp planning from a pose estimate: CAD-frame grasps, ranked, carried into the camera frame.

The open-loop recipe for known objects: annotate grasps once in the CAD frame, estimate the
object's pose, move the grasps through the pose. :class:`GraspLibrary` supplies each model's
labelled CAD-frame grasps: the annotations of ``python -m posenet.grasp.annotate`` when its index
(``grasps_info.json``) in the library folder lists the model, otherwise grasps synthesized on the
fly with a fixed count and seed (:func:`posenet.grasp.synthesis.synthesize_grasps`) and cached in
``<folder>/cache/`` (one file per model, mode, collision method, count and seed, written
atomically), so that every
evaluation of a dataset uses the same grasps. The default folder is the dataset's
``models/grasps``, where the annotation tool writes for folder sources.

:func:`top_grasps` ranks a model's grasps once, in the CAD frame: those that hold at the largest
friction of the grid and are free of collisions with the object (and, for objects standing on a
table, with the plane under the upright model) and not empty, by GraspNet's score
``1.1 - mu_min``, after GraspNet's NMS (3 cm, 30 deg); :func:`plan_grasps` moves them through an
estimate: the rigid pose (instance level) or the similarity pose with the grasps of a
category-level shape (:func:`posenet.grasp.transfer.category_grasps_to_camera`).

Convention:
    Poses map CAD points to the camera (``x = R p + t``), NOCS poses map ``nocs - 0.5``
    (``x = s R q + t``). Planned grasps are in the camera frame and unlabelled: whether they hold
    is decided on the object's true pose (:mod:`posenet.evaluation.grasp_scoring`).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from posenet.assets.model import ObjectModel
from posenet.grasp.evaluation import select_top_grasps
from posenet.grasp.grasps import Grasps
from posenet.grasp.gripper import ParallelJawGripper
from posenet.grasp.quality import FRICTION_GRID
from posenet.grasp.synthesis import MODES, synthesize_grasps
from posenet.grasp.transfer import category_grasps_to_camera, pose_matrix

__all__ = ["GRASPS_FOLDER", "GraspLibrary", "plan_grasps", "top_grasps"]

GRASPS_FOLDER = "grasps"
"""The library's folder inside a dataset's models folder."""
_INDEX_FILE = "grasps_info.json"


class GraspLibrary:
    """Labelled CAD-frame grasps per model, annotated or synthesized and cached.

    Args:
        directory: the library folder (a dataset's ``models/grasps``).
        count: candidates synthesized per model when no annotation exists.
        seed: base seed of the synthesis; model ``obj_id`` uses ``[seed, obj_id]`` as the
            annotation tool does.
        mode: ``"6dof"`` or ``"topdown"``.
        gripper: the gripper (preset name, fields or instance; None: the default).
        collision: collision labels of synthesized grasps, ``"fast"`` or ``"exact"``; use the
            method the evaluation executes grasps with, so that an exact pose keeps every label.
    """

    def __init__(
        self,
        directory: str | os.PathLike,
        count: int = 500,
        seed: int = 0,
        mode: str = "6dof",
        gripper: ParallelJawGripper | str | dict | None = None,
        collision: str = "fast",
    ) -> None:
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise ValueError(f"count: expected a positive integer, got {count!r}")
        if mode not in MODES:
            raise ValueError(f"mode: unknown {mode!r}; expected one of {list(MODES)}")
        self.directory = Path(directory)
        self.count = int(count)
        self.seed = int(seed)
        self.mode = mode
        self.gripper = ParallelJawGripper.from_config(gripper)
        self.collision = collision
        self._loaded: dict[int, Grasps] = {}
        self._annotations = self._read_index()

    def _read_index(self) -> dict[str, str]:
        index = self.directory / _INDEX_FILE
        if not index.is_file():
            return {}
        try:
            entries = json.loads(index.read_text(encoding="utf-8"))["models"]
            return {str(name): str(entry["file"]) for name, entry in entries.items()}
        except (OSError, ValueError, KeyError, TypeError) as error:
            raise ValueError(
                f"grasp annotations: cannot read the index {index}: {error}"
            ) from error

    def cache_path(self, model: ObjectModel) -> Path:
        """Where the synthesized grasps of ``model`` are cached."""
        name = f"{model.name}-{self.mode}-{self.collision}-n{self.count}-s{self.seed}.npz"
        return self.directory / "cache" / name

    def source(self, model: ObjectModel) -> str:
        """``"annotation"`` or ``"synthesized"``: where the grasps of ``model`` come from."""
        return "annotation" if model.name in self._annotations else "synthesized"

    def grasps(self, model: ObjectModel) -> Grasps:
        """The labelled CAD-frame grasps of ``model`` (read, or synthesized and cached)."""
        if model.obj_id in self._loaded:
            return self._loaded[model.obj_id]
        if model.name in self._annotations:
            grasps = Grasps.load(self.directory / self._annotations[model.name])
        else:
            path = self.cache_path(model)
            if path.is_file():
                grasps = Grasps.load(path)
            else:
                model_seed = int(
                    np.random.SeedSequence([self.seed, int(model.obj_id)]).generate_state(1)[0]
                )
                grasps = synthesize_grasps(
                    model,
                    self.count,
                    mode=self.mode,
                    gripper=self.gripper,
                    seed=model_seed,
                    collision=self.collision,
                )
                grasps.save(path)
        if not grasps.labelled:
            raise ValueError(
                f"grasps of {model.name!r}: expected labelled grasps, got unlabelled ones"
            )
        self._loaded[model.obj_id] = grasps
        return grasps


def top_grasps(grasps: Grasps, k: int, use_plane: bool = False) -> Grasps:
    """The best ``k`` grasps of a model in its CAD frame (see the module docstring).

    Args:
        grasps: labelled CAD-frame grasps.
        k: how many, >= 1.
        use_plane: also require no collision with the labels' support plane (the plane under the
            model standing upright, y up): for objects standing on a table; off for objects
            without a support, or in arbitrary orientations.

    Returns:
        at most ``k`` grasps, best first.
    """
    if isinstance(k, bool) or not isinstance(k, int) or k < 1:
        raise ValueError(f"k: expected a positive integer, got {k!r}")
    if not grasps.labelled:
        raise ValueError("grasps: expected labelled grasps, got unlabelled ones")
    holding = grasps.success([max(FRICTION_GRID)], use_plane=use_plane)[:, 0]
    candidates = grasps[np.flatnonzero(holding)]
    if len(candidates) == 0:
        return candidates
    order = select_top_grasps(candidates.poses, candidates.scores, per_object=k, total=k)
    return candidates[order]


def plan_grasps(
    grasps: Grasps,
    R: np.ndarray,
    t: np.ndarray,
    scale: float = 1.0,
    level: str = "instance",
    shape: ObjectModel | None = None,
) -> tuple[Grasps, np.ndarray]:
    """Camera-frame grasps of one object through its estimated pose.

    Args:
        grasps: CAD-frame grasps (of the instance's model, or at category level of ``shape``).
        R: estimated rotation, (3, 3).
        t: estimated translation, metres, (3,): the CAD origin (instance level) or the box
            centre (category level).
        scale: the NOCS scale (box diagonal, metres) at category level.
        level: ``"instance"`` (rigid pose) or ``"category"`` (similarity pose: positions scale
            by ``scale / shape.diagonal``).
        shape: the model the grasps belong to, for ``"category"``.

    Returns:
        ``(grasps_cam, fits)``: the camera-frame grasps and a (G,) bool mask of those whose width
        fits the gripper (all True at instance level).

    Raises:
        ValueError: a non-finite pose (a failed estimate has none to plan with), an unknown
            level, or a missing shape.
    """
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t)) and np.isfinite(scale)):
        raise ValueError(
            "R, t, scale: a failed estimate (NaN pose) has no pose to plan grasps with"
        )
    if level == "instance":
        return grasps.transformed(pose_matrix(R, t)), np.ones(len(grasps), dtype=bool)
    if level == "category":
        if shape is None:
            raise ValueError(
                "shape: category-level planning needs the model the grasps were annotated on"
            )
        return category_grasps_to_camera(grasps, shape, float(scale), R, t)
    raise ValueError(f"level: expected 'instance' or 'category', got {level!r}")
