"""Learning curves: validation accuracy per class against training time (and steps).

    python -m benchmarks.bench_learning --name nocs_default --minutes 5,10,20,30 experiment=nocs
    python -m benchmarks.bench_learning --name rgbd --minutes none --every-steps 250 \
        experiment=nocs model.inputs=rgbd

Trains one experiment exactly as ``python train.py`` would (the remaining arguments are Hydra
overrides of configs/train.yaml) and, at fixed points of *training* time (``--minutes``: the
clock stops while it evaluates) or every ``--every-steps`` optimisation steps, fits the poses of
the validation crops with the model's own validation fit and scores them per class: median
rotation error (degrees, symmetry aware), the share within 5deg5cm, 10deg5cm and 10deg10cm,
and the mean of each over the classes. The run ends at the experiment's ``trainer.max_steps`` or
at the last ``--minutes`` point, whichever comes first, so a point after the schedule's end is
not reached.

``--summarize a.json b.json ...`` prints one markdown table of finished curves (how
docs/results/learning.md is made from the committed curves).

Writes ``docs/results/learning/learning_<name>.json`` (the curve, the configuration overrides, the
commit, the machine and the load) and ``learning_<name>.png`` (metric against minutes, a line
per class), and prints the table. Training time is only comparable between runs on a quiet
machine: the load average at the start and the end is recorded with the curve. Runs that share
the machine are compared by ``step`` instead.

Per-crop accuracies use the ground-truth crop (no detection) and differ from ``eval.py``'s
average precision, which ranks detections by score; the final numbers of a configuration come
from ``eval.py`` on the test split.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import torch
from lightning.pytorch.utilities import move_data_to_device

from benchmarks.harness import RESULTS_DIR, SCRATCH_DIR, write_report

REPO_ROOT = Path(__file__).resolve().parents[1]
# Curves are committed beside their write-up (docs/results/learning.md), or go where
# POSENET_BENCHMARK_RESULTS sends every benchmark's results (benchmarks.run --quick).
LEARNING_DIR = (
    RESULTS_DIR
    if "POSENET_BENCHMARK_RESULTS" in os.environ
    else REPO_ROOT / "docs" / "results" / "learning"
)
THRESHOLDS = ((5.0, 5.0), (10.0, 5.0), (10.0, 10.0))
"""(degrees, centimetres) pairs of the accuracies on each curve."""


def _accuracy_name(degrees: float, centimetres: float) -> str:
    return f"acc_{degrees:g}deg{centimetres:g}cm"


def class_scores(
    rotation: torch.Tensor, translation: torch.Tensor, classes: torch.Tensor, names: dict[int, str]
) -> dict[str, dict[str, float]]:
    """Per-class and mean scores of per-crop errors.

    Args:
        rotation: rotation errors (N,), radians; inf for a failed fit.
        translation: translation errors (N,), metres; inf for a failed fit.
        classes: class index of each crop (N,).
        names: class index -> name in the table.

    Returns:
        ``{class name: {"count", "median_rotation_deg", acc_*}}`` with a ``"mean"`` entry that
        averages each score over the classes present (each class weighs the same, as a mAP).
    """
    scores: dict[str, dict[str, float]] = {}
    degrees = torch.rad2deg(rotation)
    centimetres = 100.0 * translation
    for index in sorted(int(c) for c in classes.unique()):
        keep = classes == index
        row = {"count": int(keep.sum()), "median_rotation_deg": float(degrees[keep].median())}
        for d, c in THRESHOLDS:
            row[_accuracy_name(d, c)] = float(
                ((degrees[keep] <= d) & (centimetres[keep] <= c)).double().mean()
            )
        scores[names.get(index, str(index))] = row
    keys = [k for k in next(iter(scores.values())) if k != "count"]
    scores["mean"] = {
        "count": int(classes.numel()),
        **{k: sum(s[k] for s in scores.values()) / len(scores) for k in keys},
    }
    return scores


class LearningCurve(pl.Callback):
    """Evaluate the validation crops per class at points of training time or steps.

    Args:
        minutes: training-time points (minutes, evaluation excluded); the run stops after the
            last one.
        every_steps: evaluate every this many steps as well (0: only at ``minutes``).
        max_batches: validation batches per evaluation (None: all).
        names: class index -> name.
        on_point: called with the callback after each evaluation (to write the curve so far, so
            that an interrupted run keeps it).
    """

    def __init__(
        self,
        minutes: list[float],
        every_steps: int = 0,
        max_batches: int | None = None,
        names: dict[int, str] | None = None,
        on_point: Any = None,
    ) -> None:
        self.points = sorted(float(m) * 60.0 for m in minutes)
        self.every_steps = int(every_steps)
        self.max_batches = max_batches
        self.names = dict(names or {})
        self.on_point = on_point
        self.curve: list[dict[str, Any]] = []
        self._start = 0.0
        self._paused = 0.0
        self._next = 0

    def training_seconds(self) -> float:
        return time.perf_counter() - self._start - self._paused

    def on_train_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        self._start = time.perf_counter()

    def on_train_batch_end(
        self,
        trainer: pl.Trainer,
        pl_module: pl.LightningModule,
        outputs: Any,
        batch: Any,
        batch_idx: int,
    ) -> None:
        seconds = self.training_seconds()
        step = trainer.global_step
        due_time = self._next < len(self.points) and seconds >= self.points[self._next]
        due_step = self.every_steps > 0 and step % self.every_steps == 0
        if due_time or due_step:
            while self._next < len(self.points) and seconds >= self.points[self._next]:
                self._next += 1
            self.evaluate(trainer, pl_module, seconds)
        if self.points and self._next >= len(self.points):
            trainer.should_stop = True

    def on_train_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if not self.curve or self.curve[-1]["step"] != trainer.global_step:
            self.evaluate(trainer, pl_module, self.training_seconds())

    def evaluate(self, trainer: pl.Trainer, pl_module: pl.LightningModule, seconds: float) -> None:
        start = time.perf_counter()
        was_training = pl_module.training
        pl_module.eval()
        rotation, translation, classes = [], [], []
        loader = trainer.datamodule.val_dataloader()
        loader = loader[0] if isinstance(loader, (list, tuple)) else loader
        with torch.no_grad():
            for index, batch in enumerate(loader):
                if self.max_batches is not None and index >= self.max_batches:
                    break
                batch = move_data_to_device(batch, pl_module.device)
                r, t = pl_module.pose_errors(batch, seed=index)
                rotation.append(r.cpu())
                translation.append(t.cpu())
                classes.append(batch["class_index"].cpu())
        pl_module.train(was_training)
        scores = class_scores(
            torch.cat(rotation), torch.cat(translation), torch.cat(classes), self.names
        )
        evaluation = time.perf_counter() - start
        self._paused += evaluation
        self.curve.append(
            {
                "minutes": seconds / 60.0,
                "step": int(trainer.global_step),
                "evaluation_s": evaluation,
                "scores": scores,
            }
        )
        if self.on_point is not None:
            self.on_point(self)
        mean = scores["mean"]
        print(
            f"learning curve: {seconds / 60:.1f} min, step {trainer.global_step}: mean median "
            f"{mean['median_rotation_deg']:.1f} deg, 10deg5cm {100 * mean['acc_10deg5cm']:.1f}%  "
            + " ".join(
                f"{n} {100 * s['acc_10deg5cm']:.0f}" for n, s in scores.items() if n != "mean"
            ),
            flush=True,
        )


def _class_names(cfg: Any) -> dict[int, str]:
    from posenet.assets.categories import CATEGORIES

    if str(cfg.data.get("classes", "category")) == "category":
        return {cid - 1: name for cid, name in CATEGORIES.items()}
    return {}


def _plot(curve: list[dict[str, Any]], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(curve[0]["scores"])
    figure, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for name in names:
        style = {"color": "black", "linewidth": 2.5} if name == "mean" else {}
        minutes = [p["minutes"] for p in curve]
        axes[0].plot(
            minutes,
            [100 * p["scores"][name]["acc_10deg5cm"] for p in curve],
            marker="o",
            label=name,
            **style,
        )
        axes[1].plot(
            minutes,
            [p["scores"][name]["median_rotation_deg"] for p in curve],
            marker="o",
            label=name,
            **style,
        )
    axes[0].set(xlabel="training minutes", ylabel="10deg5cm (%)", ylim=(0, 100), title=title)
    axes[1].set(xlabel="training minutes", ylabel="median rotation error (deg)", yscale="log")
    axes[1].legend(fontsize=8)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(path.name + ".tmp.png")
    figure.savefig(temporary, dpi=80)
    plt.close(figure)
    os.replace(temporary, path)


def summary_table(reports: list[dict[str, Any]]) -> str:
    """A markdown table of curves: one row per run and evaluation point, the mean and each class's
    10deg5cm, and the median rotation error, from the JSON reports of :func:`main`."""
    from benchmarks.harness import markdown_table

    classes: list[str] = []
    for report in reports:
        for point in report["curve"]:
            classes += [n for n in point["scores"] if n != "mean" and n not in classes]
    columns = [
        "run",
        "overrides",
        "step",
        "minutes",
        "s/step",
        "mean 10deg5cm",
        *classes,
        "mean median deg",
    ]
    rows = []
    for report in reports:
        name = report["name"].removeprefix("learning_")
        overrides = " ".join(
            o for o in report.get("overrides", []) if not o.startswith(("paths.", "experiment="))
        )
        for point in report["curve"]:
            scores = point["scores"]
            rows.append(
                [
                    name,
                    overrides,
                    point["step"],
                    round(point["minutes"], 1),
                    round(report.get("seconds_per_step") or float("nan"), 2),
                    round(100 * scores["mean"]["acc_10deg5cm"], 1),
                    *[
                        round(100 * scores[c]["acc_10deg5cm"], 1) if c in scores else ""
                        for c in classes
                    ],
                    round(scores["mean"]["median_rotation_deg"], 1),
                ]
            )
    return markdown_table(columns, rows)


def _minutes(text: str) -> list[float]:
    if text.strip().lower() in ("", "none"):
        return []
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated minutes such as 5,10,20,30, got {text!r}"
        ) from None
    if any(not math.isfinite(v) or v < 0 for v in values):
        raise argparse.ArgumentTypeError(f"expected non-negative minutes, got {text!r}")
    return values


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--name", help="name of the curve (file names)")
    parser.add_argument(
        "--summarize",
        nargs="+",
        metavar="JSON",
        type=Path,
        help="print the table of these curves' JSON files instead of training",
    )
    parser.add_argument(
        "--minutes",
        type=_minutes,
        default=[5.0, 10.0, 20.0, 30.0],
        help="training-time points, comma separated (5,10,20,30); 'none' for step points only",
    )
    parser.add_argument("--every-steps", type=int, default=0, help="also evaluate every N steps")
    parser.add_argument(
        "--max-batches", type=int, default=None, help="validation batches per evaluation"
    )
    parser.add_argument("overrides", nargs="*", help="Hydra overrides of configs/train.yaml")
    args = parser.parse_args(argv)
    if args.summarize:
        print(summary_table([json.loads(path.read_text()) for path in args.summarize]))
        return
    if not args.name:
        parser.error("--name is required to train a curve")

    from hydra import compose, initialize_config_dir
    from omegaconf import open_dict

    sys.path.insert(0, str(REPO_ROOT))
    from posenet.run_files import unique_run_name
    from train import train

    # One directory per run: a curve trained again under its name does not reuse the last one.
    output_dir = SCRATCH_DIR / "learning_runs" / args.name / unique_run_name()
    overrides = [
        f"paths.root_dir={REPO_ROOT}",
        f"paths.output_dir={output_dir}",
        "test=false",
        *args.overrides,
    ]
    with initialize_config_dir(config_dir=str(REPO_ROOT / "configs"), version_base="1.3"):
        cfg = compose("train", overrides=overrides)
    with open_dict(cfg):
        # Lightning's own validation would cost time in the middle of the curve.
        cfg.trainer.limit_val_batches = 0
        cfg.trainer.val_check_interval = None
        cfg.trainer.check_val_every_n_epoch = 1
        if cfg.get("callbacks") and "model_checkpoint" in cfg.callbacks:
            cfg.callbacks.model_checkpoint.monitor = None
    load_start = os.getloadavg()
    wall = time.perf_counter()

    def report(curve: LearningCurve, global_step: int | None = None) -> None:
        _write_curve(
            args.name,
            args.overrides,
            curve.curve,
            global_step,
            time.perf_counter() - wall,
            load_start,
        )

    curve = LearningCurve(
        args.minutes, args.every_steps, args.max_batches, _class_names(cfg), on_point=report
    )
    result = train(cfg, extra_callbacks=[curve])
    report(curve, result["global_step"])


def _write_curve(
    name: str,
    overrides: list[str],
    curve: list[dict[str, Any]],
    global_step: int | None,
    wall: float,
    load_start: tuple[float, float, float],
) -> None:
    """The JSON report, table and plot of a curve so far (``global_step`` None while training)."""
    columns = [
        "minutes",
        "step",
        "class",
        "median rot (deg)",
        "5deg5cm (%)",
        "10deg5cm (%)",
        "10deg10cm (%)",
        "crops",
    ]
    rows = []
    for point in curve:
        for label, s in point["scores"].items():
            rows.append(
                [
                    round(point["minutes"], 2),
                    point["step"],
                    label,
                    s["median_rotation_deg"],
                    100 * s["acc_5deg5cm"],
                    100 * s["acc_10deg5cm"],
                    100 * s["acc_10deg10cm"],
                    s["count"],
                ]
            )
    plot = LEARNING_DIR / f"learning_{name}.png"
    _plot(curve, plot, name)
    step_time = curve[-1]["minutes"] * 60.0 / max(1, curve[-1]["step"])
    write_report(
        f"learning_{name}",
        columns,
        rows,
        directory=LEARNING_DIR,
        overrides=overrides,
        curve=curve,
        seconds_per_step=step_time if math.isfinite(step_time) else None,
        global_step=global_step,
        finished=global_step is not None,
        wall_seconds=wall,
        load_average={"start": load_start, "end": os.getloadavg()},
        plot=str(plot.relative_to(REPO_ROOT)) if plot.is_relative_to(REPO_ROOT) else str(plot),
    )


if __name__ == "__main__":
    main()
