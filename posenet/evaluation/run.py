"""One evaluation: a checkpoint or a results file in, metrics and figures out.

:func:`evaluate` is the body of ``python eval.py``: it takes the composed configs/eval.yaml,
checks every option before any work, then

- checkpoint mode (``ckpt_path``): loads the model with its run configuration and class mapping
  (:func:`posenet.models.checkpointing.load_checkpoint`), estimates every target of the test
  split of the run's dataset (:mod:`posenet.evaluation.pipeline`), cropped around the
  ground-truth boxes or, with ``detections=<file>``, every detection of a BOP detections file
  (:mod:`posenet.evaluation.detections`), and writes the estimates as a results file
  (``predictions.csv`` in BOP's format, or ``predictions.json`` in the NOCS results format) plus
  ``estimates.json`` (every estimate's success, failure reason and stage timings);
- predictions mode (``predictions``): reads a results file against a dataset
  (:mod:`posenet.evaluation.results_files`), or the published NOCS results pickles (a ``.pkl``
  file or a folder of them), which carry their own ground truths (no ``data.root``);

and scores the estimates (:mod:`posenet.evaluation.scoring`; with ``grasp=true`` also
:mod:`posenet.evaluation.grasp_scoring`) into the evaluation's directory
(:mod:`posenet.evaluation.report`: metrics.json, metrics.md, plots, qualitative images). The
``crops`` setting of every report says where the crops came from: ``ground-truth boxes``,
``detections <path>`` (with the counts of records read, used and ignored), or, for a scored
results file, that posenet made none.

:func:`evaluate_checkpoint` and :func:`score_results_file` do the same from Python, with the
options of configs/eval.yaml as Hydra overrides.
"""

from __future__ import annotations

import json
import logging
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from posenet.evaluation.detections import GROUND_TRUTH_CROPS, EvaluationDetections, load_detections
from posenet.evaluation.pipeline import LEVELS, estimate_images, evaluation_crops, timing_summary
from posenet.evaluation.results_files import (
    carries_ground_truths,
    read_pickled_results,
    read_results,
    results_level,
    write_nocs_pickles,
    write_results,
)
from posenet.evaluation.scoring import (
    CategoryEvaluation,
    EvaluationImage,
    InstanceEvaluation,
    evaluation_image,
    score_categories,
    score_instances,
)
from posenet.run_files import claim_run_directory, unique_run_name

__all__ = [
    "EvaluationResult",
    "check_options",
    "eval_config",
    "evaluate",
    "evaluate_checkpoint",
    "score_results_file",
]

log = logging.getLogger(__name__)

CONFIG_DIR = Path(__file__).resolve().parents[2] / "configs"
"""The repository's configs/ (posenet runs from its checkout)."""
CATEGORY_SHAPES = ("instance", "canonical")
"""Grasps at category level: on the instance's own model, or on its category's canonical one."""


@dataclass(frozen=True)
class EvaluationResult:
    """What an evaluation wrote.

    Attributes:
        metrics: the metrics.json payload (``level``, ``source``, ``settings``, ``summary``,
            ``per_object`` or ``per_class``, ``timing``, ``grasp``).
        files: file name -> path, in ``output_dir``.
        output_dir: the evaluation's directory.
        table: the markdown tables of metrics.md.
    """

    metrics: dict[str, Any]
    files: dict[str, Path]
    output_dir: Path
    table: str


# ---------------------------------------------------------------------------- options
def _device(name: str):
    import torch

    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name not in ("cpu", "cuda") and not name.startswith("cuda:"):
        raise ValueError(f"device: expected cpu, cuda, cuda:<index> or auto, got {name!r}")
    return torch.device(name)


def check_options(cfg: DictConfig) -> None:
    """Refuse a bad option of configs/eval.yaml before any work (each message names it).

    Raises:
        ValueError: both or neither of ``ckpt_path`` and ``predictions``, ``detections`` without
            a checkpoint, a missing file, or an option outside its range.
    """
    from posenet.inference.estimator import FITTINGS, REFINEMENTS
    from posenet.metrics.bop import BOP_POINT_SOURCES

    if bool(cfg.ckpt_path) == bool(cfg.predictions):
        raise ValueError(
            "ckpt_path, predictions: expected exactly one of them (a checkpoint to evaluate, or a "
            "results file to score)"
        )
    if cfg.ckpt_path and not Path(str(cfg.ckpt_path)).is_file():
        raise ValueError(f"ckpt_path: no checkpoint at {cfg.ckpt_path}")
    if cfg.get("detections"):
        if not cfg.ckpt_path:
            raise ValueError(
                "detections: external detections are cropped for a model (ckpt_path=<ckpt>); "
                "a predictions file is scored as it is"
            )
        if not Path(str(cfg.detections)).is_file():
            raise ValueError(f"detections: no detections file at {cfg.detections}")
    if cfg.predictions:
        predictions = Path(str(cfg.predictions))
        if not predictions.is_file() and not predictions.is_dir():
            raise ValueError(f"predictions: no predictions file at {cfg.predictions}")
        results_level(predictions)
        if not cfg.data.root and not carries_ground_truths(predictions):
            raise ValueError(
                "data.root: scoring a predictions file needs the dataset it refers to "
                "(data.root=<dataset>)"
            )
        if cfg.grasp and carries_ground_truths(predictions):
            raise ValueError(
                "grasp: grasp success needs the dataset's models, which results pickles lack"
            )
    if cfg.data.root and not Path(str(cfg.data.root)).is_dir():
        raise ValueError(f"data.root: no dataset at {cfg.data.root}")
    fraction = _number(cfg.data.min_visible_fraction, "data.min_visible_fraction")
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(
            f"data.min_visible_fraction: expected a fraction in [0, 1], got {fraction}"
        )
    if (
        cfg.data.min_box_size is not None
        and _number(cfg.data.min_box_size, "data.min_box_size") < 0
    ):
        raise ValueError(f"data.min_box_size: expected pixels >= 0, got {cfg.data.min_box_size}")
    if cfg.data.limit is not None and (
        isinstance(cfg.data.limit, bool)
        or not isinstance(cfg.data.limit, int)
        or cfg.data.limit < 1
    ):
        raise ValueError(
            f"data.limit: expected a positive number of images, got {cfg.data.limit!r}"
        )
    _device(str(cfg.device))
    if cfg.fitting not in FITTINGS:
        raise ValueError(f"fitting: expected one of {list(FITTINGS)}, got {cfg.fitting!r}")
    if cfg.refine is not None and cfg.refine not in REFINEMENTS:
        raise ValueError(f"refine: expected one of {list(REFINEMENTS)} or null, got {cfg.refine!r}")
    if str(cfg.bop.points) not in BOP_POINT_SOURCES:
        raise ValueError(
            f"bop.points: expected one of {list(BOP_POINT_SOURCES)}, got {cfg.bop.points!r}"
        )
    if not _number(cfg.bop.max_sym_disc_step, "bop.max_sym_disc_step") > 0:
        raise ValueError(f"bop.max_sym_disc_step: expected > 0, got {cfg.bop.max_sym_disc_step}")
    if _number(cfg.num_qualitative, "num_qualitative") < 0:
        raise ValueError(f"num_qualitative: expected >= 0 images, got {cfg.num_qualitative}")
    if cfg.grasp and cfg.grasping.category_shape not in CATEGORY_SHAPES:
        raise ValueError(
            f"grasping.category_shape: expected one of {list(CATEGORY_SHAPES)}, got "
            f"{cfg.grasping.category_shape!r}"
        )
    if cfg.get("torch_threads") is not None and _number(cfg.torch_threads, "torch_threads") < 1:
        raise ValueError(f"torch_threads: expected >= 1 or null, got {cfg.torch_threads}")


def _number(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{name}: expected a number, got {value!r}")
    return float(value)


# ---------------------------------------------------------------------------- sources
def _scenes(root: str | Path, split: str, limit: int | None):
    from posenet.data import SceneDataset

    scenes = SceneDataset(root, split=split)
    if len(scenes) == 0:
        raise ValueError(f"data.split: the dataset {root} has no {split!r} scenes")
    count = len(scenes) if limit is None else min(len(scenes), int(limit))
    return scenes, count


def _read_split(root: Path, split: str, named: str | None, settings: dict[str, Any]) -> str:
    """The dataset split that evaluating ``split`` reads, as training's stage of that name did:
    the one the run's source names, else the dataset's own
    (:func:`posenet.data.dataset.default_split`: a NOCS CAMERA root has no test split, its test
    stage reads CAMERA25, the val folder); recorded in ``settings`` when it is another."""
    from posenet.data.dataset import default_split

    read = named if named is not None else default_split(root, split)
    if read is None:
        raise ValueError(f"data.split: the dataset {root} has no split for {split!r}")
    if read != split:
        settings["split_read"] = read
    return read


def _run_source(run: DictConfig, split: str) -> Mapping[str, Any]:
    sources = OmegaConf.select(run, "data.sources") or {}
    for source in sources.values():
        if (source.get("splits") or {}).get(split, split) is not None:
            return source
    raise ValueError(
        f"data.root: the run has no data source with a {split!r} split; give data.root=<dataset>"
    )


@dataclass(frozen=True)
class _Estimated:
    """What either mode hands to scoring: the images, their estimates and how they were made."""

    level: str
    root: Path
    scenes: Any
    images: list[EvaluationImage]
    estimates: list
    rgb: dict[int, np.ndarray]
    source: str
    timing: dict[str, Any] | None


def _estimator(cfg: DictConfig, model, models: Mapping[int, Any]):
    from posenet.inference import PoseEstimator, model_kind

    kind = model_kind(model)
    refine = cfg.refine
    if refine is None:
        refine = "icp" if kind == "coords" and cfg.fitting == "umeyama" else "none"
    options = OmegaConf.to_container(cfg.estimator, resolve=True)
    options["icp_distances"] = tuple(options["icp_distances"])
    return PoseEstimator(model, fitting=cfg.fitting, refine=refine, models=models, **options)


def _from_checkpoint(cfg: DictConfig, out: Path, settings: dict[str, Any]) -> _Estimated:
    from posenet.atomic_io import write_atomic
    from posenet.evaluation.report import json_ready, qualitative_image_indices
    from posenet.models.checkpointing import load_checkpoint

    ckpt = Path(str(cfg.ckpt_path))
    device = _device(str(cfg.device))
    loaded = load_checkpoint(ckpt, cfg.run_config, device)
    if loaded.classes is None:
        raise ValueError(
            f"ckpt_path: {ckpt} is a {type(loaded.model).__name__}, which estimates no object "
            "poses (eval.py evaluates Nocs, DenseCoords, DirectPose, PointPose, PointNocs and "
            "PointCoords checkpoints)"
        )
    split = settings["split"]
    named = None
    if cfg.data.root:
        root = Path(str(cfg.data.root))
    else:
        source = _run_source(loaded.run, split)
        root = Path(str(source["root"]))
        named = (source.get("splits") or {}).get(split)
    scenes, count = _scenes(root, _read_split(root, split, named, settings), cfg.data.limit)
    detections = _detections(cfg, loaded, scenes.models)
    estimator = _estimator(cfg, loaded.model, scenes.models)
    crops = evaluation_crops(
        scenes,
        OmegaConf.to_container(loaded.run.data.crop, resolve=True),
        classes=loaded.classes,
        object_ids=loaded.object_ids,
        min_visible_fraction=float(cfg.data.min_visible_fraction),
        min_box_size=cfg.data.min_box_size,
        # A model that takes depth as an input reads the crop's camera points; a point model
        # (PointPose) also the object's mask.
        points=getattr(loaded.model.hparams, "inputs", "rgb") == "rgbd",
        mask="mask" in getattr(loaded.model, "crop_inputs", ()),
    )
    estimated = estimate_images(
        estimator,
        scenes,
        crops,
        count,
        min_visible_fraction=float(cfg.data.min_visible_fraction),
        seed=int(cfg.seed),
        keep_rgb=qualitative_image_indices(int(cfg.num_qualitative), count),
        progress=bool(cfg.progress),
        detections=detections,
    )
    level = LEVELS[estimator.kind]
    settings.update(
        estimator.settings(),
        run_config=str(loaded.run_config),
        dataset=str(root),
        checkpoint_step=loaded.global_step,
    )
    settings.update({"crops": GROUND_TRUTH_CROPS} if detections is None else detections.settings())
    settings["predictions_file"] = str(
        write_results(out, level, estimated.images, estimated.estimates)
    )
    if level == "category":
        settings["nocs_pickles"] = str(
            write_nocs_pickles(
                out / "nocs_results", estimated.images, estimated.estimates, settings["split"]
            )
        )
    write_atomic(out / "estimates.json", json.dumps(json_ready(estimated.records)) + "\n")
    timing = timing_summary(estimated.records, estimated.images, str(device))
    return _Estimated(
        level,
        root,
        scenes,
        estimated.images,
        estimated.estimates,
        estimated.rgb,
        f"checkpoint {ckpt}",
        timing,
    )


def _detections(cfg: DictConfig, loaded, models: Mapping[int, Any]) -> EvaluationDetections | None:
    """The checked detections of ``detections=<file>``, or None for ground-truth crops."""
    from posenet.inference import model_kind

    if not cfg.get("detections"):
        return None
    model = loaded.model
    reads_mask = "mask" in getattr(model, "crop_inputs", ())
    num_classes = getattr(model.hparams, "num_classes", None)
    return load_detections(
        Path(str(cfg.detections)),
        level=LEVELS[model_kind(model)],
        classes=loaded.classes,
        object_ids=loaded.object_ids,
        models=models,
        num_classes=None if num_classes is None else int(num_classes),
        needs_mask=type(model).__name__ if reads_mask else None,
    )


def _from_file(cfg: DictConfig, settings: dict[str, Any]) -> _Estimated:
    from posenet.evaluation.report import qualitative_image_indices

    # posenet made no crops: the results file's method did, from whatever it detected.
    settings["crops"] = "none by posenet (a results file is scored)"
    path = Path(str(cfg.predictions))
    if carries_ground_truths(path):
        # The pickles hold the ground truths: no dataset, no images to draw, no timings.
        images, estimates = read_pickled_results(path)
        return _Estimated(
            "category", path, None, images, estimates, {}, f"predictions {path}", None
        )
    root = Path(str(cfg.data.root))
    split = _read_split(root, settings["split"], None, settings)
    scenes, count = _scenes(root, split, cfg.data.limit)
    keep = set(qualitative_image_indices(int(cfg.num_qualitative), count))
    images, rgb = [], {}
    for index in range(count):
        item = scenes[index]
        images.append(evaluation_image(item, index, cfg.data.min_visible_fraction))
        if index in keep:
            rgb[index] = item["rgb"]
    level, estimates = read_results(path, images, scenes.models, split)
    settings["dataset"] = str(root)
    times = {e.image_id: e.image_time for e in estimates if e.image_time >= 0}
    timing = None
    if times:
        timing = {
            "images": len(times),
            "device": "as reported in the file",
            "ms_per_image": {"total": 1000.0 * float(np.mean(list(times.values())))},
        }
    return _Estimated(level, root, scenes, images, estimates, rgb, f"predictions {path}", timing)


# ---------------------------------------------------------------------------- scoring
def _score(cfg: DictConfig, run: _Estimated, settings: dict[str, Any]):
    if run.level == "category":
        if cfg.bop.vsd:
            log.warning("bop.vsd: VSD is an instance-level metric; not computed for NOCS results")
        return score_categories(run.images, run.estimates)
    options = cfg.bop
    settings.update(
        bop_points=str(options.points),
        max_sym_disc_step=float(options.max_sym_disc_step),
        vsd=bool(options.vsd),
    )

    def observed_depth(image: EvaluationImage) -> np.ndarray:
        return run.scenes[image.index]["depth"]

    return score_instances(
        run.images,
        run.estimates,
        run.scenes.models,
        bop_points=str(options.points),
        max_sym_disc_step=float(options.max_sym_disc_step),
        observed_depth=observed_depth if options.vsd else None,
    )


def _target_errors(level: str, evaluation) -> dict[str, np.ndarray]:
    add_s = (
        evaluation.add_s_error
        if level == "instance"
        else np.full(evaluation.rotation_error.shape, np.inf)
    )
    return {
        "rotation": evaluation.rotation_error,
        "translation": evaluation.translation_error,
        "add_s": add_s,
    }


def _canonical_shapes(models: Mapping[int, Any]) -> dict[str, Any]:
    """Category name -> the category's first training model (lowest obj_id)."""
    shapes: dict[str, Any] = {}
    for obj_id in sorted(models):
        model = models[obj_id]
        if model.category and model.split == "train":
            shapes.setdefault(model.category, model)
    return shapes


def _grasps(cfg: DictConfig, run: _Estimated, evaluation, draw: Sequence[str]):
    from posenet.evaluation.grasp_scoring import score_grasps
    from posenet.evaluation.scoring import associate
    from posenet.inference.grasp_planning import GRASPS_FOLDER, GraspLibrary

    options = cfg.grasping
    models = run.scenes.models
    directory = Path(options.library) if options.library else run.root / "models" / GRASPS_FOLDER
    library = GraspLibrary(
        directory,
        count=int(options.count),
        seed=int(options.seed),
        mode=options.mode,
        gripper=options.gripper,
        collision=options.collision,
    )
    shapes = (
        _canonical_shapes(models)
        if run.level == "category" and options.category_shape == "canonical"
        else {}
    )

    def shape_for(target):
        return shapes.get(models[target.obj_id].category, models[target.obj_id])

    matches, _ = associate(run.images, run.estimates, run.level)
    return score_grasps(
        run.images,
        run.estimates,
        matches,
        _target_errors(run.level, evaluation),
        models,
        library,
        level=run.level,
        top_k=int(options.top_k),
        collision=options.collision,
        shape_for=shape_for,
        draw_images=draw,
        draw_mu=float(options.draw_mu),
    )


def _qualitative(cfg: DictConfig, run: _Estimated, grasps) -> dict[str, np.ndarray]:
    from posenet.evaluation.report import draw_boxes, qualitative_boxes
    from posenet.grasp.drawing import draw_grasps

    pictures = {}
    by_image: dict[str, list[Any]] = {}
    for estimate in run.estimates:
        by_image.setdefault(estimate.image_id, []).append(estimate)
    for image in run.images:
        if image.index not in run.rgb:
            continue
        gt_poses, gt_sizes, est_poses, est_sizes = qualitative_boxes(
            image, by_image.get(image.image_id, []), run.level, run.scenes.models
        )
        picture = draw_boxes(run.rgb[image.index], image.K, gt_poses, gt_sizes, (40, 200, 40))
        picture = draw_boxes(picture, image.K, est_poses, est_sizes, (230, 40, 40), axes=True)
        if grasps is not None:
            for planned, success in grasps.drawn.get(image.image_id, []):
                keep = slice(0, int(cfg.grasping.draw_per_object))
                colours = np.where(success[keep, None], [[0, 220, 255]], [[255, 0, 200]])
                picture = draw_grasps(picture, planned[keep], image.K, colors=colours, thickness=1)
        pictures[image.image_id] = picture
    return pictures


# ---------------------------------------------------------------------------- entry points
def evaluate(cfg: DictConfig, *, verbose: bool = True) -> EvaluationResult:
    """Evaluate a checkpoint or score a predictions file (module docstring).

    Args:
        cfg: the composed configuration of configs/eval.yaml.
        verbose: print the tables and the files written.

    Returns:
        the metrics and the files written to ``cfg.paths.output_dir``.

    Raises:
        ValueError: a bad option, a missing checkpoint, predictions file or dataset, a
            predictions file naming images or objects that are not in the dataset, or an
            ``output_dir`` that holds another run's files (config.yaml, metrics.json).
    """
    import torch

    from posenet.evaluation.report import write_evaluation_report

    check_options(cfg)
    if cfg.get("torch_threads"):
        torch.set_num_threads(int(cfg.torch_threads))
    out = Path(cfg.paths.output_dir)
    # The evaluation's config.yaml claims the directory: another run's files are never mixed in.
    claim_run_directory(cfg, out)
    settings: dict[str, Any] = {
        "split": str(cfg.data.split),
        "min_visible_fraction": float(cfg.data.min_visible_fraction),
    }
    run = _from_checkpoint(cfg, out, settings) if cfg.ckpt_path else _from_file(cfg, settings)
    evaluation = _score(cfg, run, settings)
    payload: dict[str, Any] = {
        "level": run.level,
        "source": run.source,
        "settings": settings,
        "summary": evaluation.summary(),
    }
    if isinstance(evaluation, InstanceEvaluation):
        payload["per_object"] = evaluation.per_object()
    elif isinstance(evaluation, CategoryEvaluation):
        payload["per_class"] = evaluation.exact.per_class()
        payload["num_ground_truths"] = evaluation.exact.num_ground_truths
        payload["nocs_map"] = {
            "exact": evaluation.exact.to_dict(),
            "legacy": evaluation.legacy.to_dict(),
        }
    if run.timing is not None:
        payload["timing"] = {k: v for k, v in run.timing.items() if k != "per_image_ms"}

    grasps = None
    if cfg.grasp:
        draw = [image.image_id for image in run.images if image.index in run.rgb]
        grasps = _grasps(cfg, run, evaluation, draw)
        payload["grasp"] = grasps.summary()
        if run.timing is not None and "per_image_ms" in run.timing:
            # Planning: the image's pose estimation plus moving its grasps into the camera.
            planning = [
                run.timing["per_image_ms"][i]["total"] + 1000.0 * s
                for i, s in grasps.planning_seconds.items()
            ]
            payload["grasp"]["planning_ms_per_image"] = float(np.mean(planning))

    pictures = _qualitative(cfg, run, grasps)
    files, table = write_evaluation_report(out, payload, evaluation, pictures, grasps)
    if verbose:
        print(table)
        print(f"evaluation files in {out.resolve()}:")
        for name in sorted(files):
            print(f"  {name}")
    return EvaluationResult(
        metrics=json.loads(files["metrics.json"].read_text()),
        files=files,
        output_dir=out,
        table=table,
    )


def eval_config(
    overrides: Sequence[str] = (), *, output_dir: str | os.PathLike | None = None
) -> DictConfig:
    """configs/eval.yaml composed with Hydra ``overrides``, outside a Hydra run.

    Args:
        overrides: e.g. ``["refine=none", "data.limit=10"]``.
        output_dir: the evaluation's directory; None: ``outputs/eval/<date>_<time>-<pid>``
            under the current directory (:func:`posenet.run_files.unique_run_name`, as
            configs/hydra names eval.py's directories).
    """
    from hydra import compose, initialize_config_dir

    if output_dir is None:
        output_dir = Path("outputs") / "eval" / unique_run_name()
    fixed = [f"paths.root_dir={Path.cwd()}", f"paths.output_dir={Path(output_dir).resolve()}"]
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose("eval", overrides=[*overrides, *fixed])


def evaluate_checkpoint(
    ckpt_path: str | os.PathLike,
    overrides: Sequence[str] = (),
    *,
    output_dir: str | os.PathLike | None = None,
    verbose: bool = False,
) -> EvaluationResult:
    """``python eval.py ckpt_path=<ckpt_path> <overrides>`` from Python.

    Example (a run's checkpoint, the first 10 test images, no ICP)::

        from posenet.evaluation import evaluate_checkpoint
        result = evaluate_checkpoint("outputs/nocs/<run>/checkpoints/last.ckpt",
                                     ["data.limit=10", "refine=none"])
        result.metrics["summary"]["exact"]["10deg5cm"]
    """
    cfg = eval_config([f"ckpt_path={Path(ckpt_path)}", *overrides], output_dir=output_dir)
    return evaluate(cfg, verbose=verbose)


def score_results_file(
    path: str | os.PathLike,
    dataset: str | os.PathLike | None,
    overrides: Sequence[str] = (),
    *,
    output_dir: str | os.PathLike | None = None,
    verbose: bool = False,
) -> EvaluationResult:
    """``python eval.py predictions=<path> data.root=<dataset> <overrides>`` from Python: score
    a BOP CSV (instance level) or a NOCS JSON (category level) results file; ``dataset`` None
    for NOCS results pickles, which carry their ground truths."""
    root = [] if dataset is None else [f"data.root={Path(dataset)}"]
    cfg = eval_config([f"predictions={Path(path)}", *root, *overrides], output_dir=output_dir)
    return evaluate(cfg, verbose=verbose)
