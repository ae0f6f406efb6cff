"""Summary of a rotation-representation ablation: one table, a CSV, a JSON and two plots.

    python -m posenet.reports.ablation multirun/rotation_sanity/<date_time> [--output DIR]

Reads every run below the multirun directory that left ``test_errors.npz`` and ``config.yaml``
(:mod:`posenet.run_files`) and writes, into the multirun directory unless ``--output``
says otherwise:

- ``summary.md``: per representation the mean, median, p90, p99 and max rotation error (degrees)
  and the share of test samples above 30 degrees, each as mean +- std over the runs (seeds), and
  the list of runs read;
- ``summary.csv`` and ``summary.json``: the same figures (the JSON adds every run's own figures);
- ``error_cdf.png``: the error CDF per representation, log error axis;
- ``error_vs_angle.png``: mean and max error against the ground-truth rotation angle.

Runs of different experiments (``name``), losses (``model.loss``) or test sets are refused: their
errors cannot be compared. Duplicated runs are refused too, naming both folders: two runs with the
same resolved configuration (seed included; ``paths`` and ``ckpt_path`` aside), or with identical
test errors, are one run counted twice (a copied folder, a sweep repeated under one parent), and
counting them as two seeds would understate the spread.

Convention:
    Percentiles use numpy's linear interpolation. The std over runs is the sample standard
    deviation (ddof = 1); with a single run it is reported as missing (null in the JSON).
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import io
import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import OmegaConf

from posenet.atomic_io import write_atomic
from posenet.geometry.rotations import REPRESENTATIONS
from posenet.run_files import (
    CONFIG_FILE,
    TEST_ERRORS_FILE,
    load_run_config,
    load_test_errors,
)

__all__ = [
    "STATISTICS",
    "RunRecord",
    "AblationSummary",
    "MixedRunsError",
    "DuplicateRunsError",
    "error_statistics",
    "find_runs",
    "summarize_runs",
    "summary_markdown",
    "write_summary",
    "main",
]

# Name -> (column title, unit) of the statistics of one run's errors, in table order.
STATISTICS: dict[str, tuple[str, str]] = {
    "mean": ("mean", "deg"),
    "median": ("median", "deg"),
    "p90": ("p90", "deg"),
    "p99": ("p99", "deg"),
    "max": ("max", "deg"),
    "share_above_30deg": ("> 30 deg", "%"),
}


class MixedRunsError(ValueError):
    """The runs of a directory come from different experiments, losses or test sets."""


class DuplicateRunsError(ValueError):
    """Two runs of a directory are the same run: same configuration, or identical test errors."""


# Where a run's configuration may differ from a copy of it: the paths (its own directory) and the
# checkpoint it resumed from.
_RUN_LOCAL_KEYS = ("paths", "ckpt_path")


@dataclass
class RunRecord:
    """One run of the sweep.

    Attributes:
        path: the run directory.
        experiment: the run's ``name`` (e.g. rotation_sanity).
        loss: the run's ``model.loss``.
        representation: the run's ``model.rotation``.
        seed: the run's ``seed``.
        errors: rotation error per test sample, radians, shape (N,).
        gt_angles: ground-truth rotation angle per test sample, radians, shape (N,).
        config_digest: SHA-256 of the resolved configuration without ``paths`` and
            ``ckpt_path``, or None (not compared).
    """

    path: Path
    experiment: str
    loss: str
    representation: str
    seed: int
    errors: np.ndarray
    gt_angles: np.ndarray
    config_digest: str | None = None


@dataclass
class AblationSummary:
    """Figures of an ablation.

    Attributes:
        experiment: the experiment shared by all runs.
        loss: the loss shared by all runs.
        test_samples: test samples per run.
        runs: the runs read, in table order.
        skipped: run directories without test errors (unfinished runs), not summarised.
        per_run: statistics of each run, keyed by run path.
        rows: per representation: ``{"representation", "runs", "seeds", "<stat>_mean",
            "<stat>_std"}`` for each statistic of :data:`STATISTICS`.
    """

    experiment: str
    loss: str
    test_samples: int
    runs: list[RunRecord]
    skipped: list[Path] = field(default_factory=list)
    per_run: dict[str, dict[str, float]] = field(default_factory=dict)
    rows: list[dict[str, Any]] = field(default_factory=list)


def error_statistics(errors: np.ndarray) -> dict[str, float]:
    """Statistics of one run's rotation errors.

    Args:
        errors: rotation errors, radians, shape (N,).

    Returns:
        ``mean``, ``median``, ``p90``, ``p99``, ``max`` in degrees and ``share_above_30deg`` in
        percent of the samples.
    """
    errors = np.asarray(errors, dtype=np.float64)
    if errors.ndim != 1 or errors.size == 0:
        raise ValueError(f"errors: expected a non-empty 1D array, got shape {errors.shape}")
    if not np.all(np.isfinite(errors)) or np.any(errors < 0):
        raise ValueError("errors: expected finite non-negative angles in radians")
    degrees = np.rad2deg(errors)
    return {
        "mean": float(degrees.mean()),
        "median": float(np.median(degrees)),
        "p90": float(np.percentile(degrees, 90)),
        "p99": float(np.percentile(degrees, 99)),
        "max": float(degrees.max()),
        "share_above_30deg": float(100.0 * np.mean(degrees > 30.0)),
    }


def _config_value(config: Any, dotted: str, path: Path) -> Any:
    node = config
    for key in dotted.split("."):
        if key not in node:
            raise ValueError(f"config: key {dotted!r} missing in {path}")
        node = node[key]
    return node


def _config_digest(config: Any) -> str:
    plain = OmegaConf.to_container(config, resolve=False)
    for key in _RUN_LOCAL_KEYS:
        plain.pop(key, None)
    return hashlib.sha256(json.dumps(plain, sort_keys=True, default=str).encode()).hexdigest()


def find_runs(directory: str | Path) -> tuple[list[RunRecord], list[Path]]:
    """The finished runs below ``directory`` and the run directories without test errors.

    A run is a directory holding ``config.yaml``; it is finished when ``test_errors.npz`` is
    beside it.

    Args:
        directory: a Hydra multirun directory (or any folder of runs).

    Returns:
        ``(runs, skipped)`` sorted by path.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise ValueError(f"directory: no such directory {directory}")
    runs, skipped = [], []
    for config_path in sorted(directory.rglob(CONFIG_FILE)):
        run_dir = config_path.parent
        if run_dir.name == ".hydra":
            continue
        errors_path = run_dir / TEST_ERRORS_FILE
        if not errors_path.is_file():
            skipped.append(run_dir)
            continue
        config = load_run_config(config_path)
        errors, gt_angles = load_test_errors(errors_path)
        runs.append(
            RunRecord(
                path=run_dir,
                experiment=str(_config_value(config, "name", config_path)),
                loss=str(_config_value(config, "model.loss", config_path)),
                representation=str(_config_value(config, "model.rotation", config_path)),
                seed=int(_config_value(config, "seed", config_path)),
                errors=errors,
                gt_angles=gt_angles,
                config_digest=_config_digest(config),
            )
        )
    if not runs:
        raise ValueError(
            f"directory: no finished run (a folder with {CONFIG_FILE} and {TEST_ERRORS_FILE}) "
            f"below {directory}"
        )
    return runs, skipped


def _refuse_mixed(runs: Sequence[RunRecord], attribute: str, what: str) -> Any:
    values = {getattr(run, attribute) for run in runs}
    if len(values) > 1:
        listing = ", ".join(f"{run.path}: {getattr(run, attribute)}" for run in runs)
        raise MixedRunsError(
            f"runs: expected one {what} for all runs, got {sorted(map(str, values))} ({listing})"
        )
    return values.pop()


def _refuse_duplicates(runs: Sequence[RunRecord]) -> None:
    """Raise :class:`DuplicateRunsError` naming the first two runs that are one run twice."""
    earlier: list[tuple[RunRecord, dict[str, str]]] = []
    for run in sorted(runs, key=lambda r: str(r.path)):
        arrays = (np.asarray(run.errors, np.float64), np.asarray(run.gt_angles, np.float64))
        keys = {} if run.config_digest is None else {"config": run.config_digest}
        keys["errors"] = hashlib.sha256(b"".join(a.tobytes() for a in arrays)).hexdigest()
        for first, first_keys in earlier:
            same = [name for name, value in keys.items() if first_keys.get(name) == value]
            if same:
                reasons = {
                    "config": f"the same configuration (seed {run.seed})",
                    "errors": f"identical {TEST_ERRORS_FILE}",
                }
                raise DuplicateRunsError(
                    f"runs: {first.path} and {run.path} are one run twice "
                    f"({', '.join(reasons[name] for name in same)}), a copied folder or a "
                    "repeated sweep; it would count as another seed and understate the spread: "
                    "remove one of them, or summarise the sweeps one at a time"
                )
        earlier.append((run, keys))


def _representation_order(name: str) -> tuple[int, str]:
    order = list(REPRESENTATIONS)
    return (order.index(name) if name in order else len(order), name)


def summarize_runs(runs: Sequence[RunRecord], skipped: Sequence[Path] = ()) -> AblationSummary:
    """Per-representation mean and std over runs of every statistic of :data:`STATISTICS`.

    Args:
        runs: the runs, all of one experiment, one loss and one test set.
        skipped: unfinished run directories, only listed.

    Returns:
        the summary; raises :class:`MixedRunsError` (a ValueError) for mixed runs and
        :class:`DuplicateRunsError` (a ValueError) for a run that is there twice.
    """
    if not runs:
        raise ValueError("runs: expected at least one run, got none")
    experiment = _refuse_mixed(runs, "experiment", "experiment (name)")
    loss = _refuse_mixed(runs, "loss", "loss (model.loss)")
    sizes = {run.errors.size for run in runs}
    if len(sizes) > 1:
        raise MixedRunsError(
            f"runs: expected the same test set for all runs, got sizes {sorted(sizes)}"
        )
    _refuse_duplicates(runs)
    ordered = sorted(
        runs, key=lambda run: (_representation_order(run.representation), run.seed, str(run.path))
    )
    summary = AblationSummary(
        experiment=experiment,
        loss=loss,
        test_samples=sizes.pop(),
        runs=ordered,
        skipped=list(skipped),
    )
    for run in ordered:
        summary.per_run[str(run.path)] = error_statistics(run.errors)
    for representation in dict.fromkeys(run.representation for run in ordered):
        members = [run for run in ordered if run.representation == representation]
        row: dict[str, Any] = {
            "representation": representation,
            "runs": len(members),
            "seeds": [run.seed for run in members],
        }
        for name in STATISTICS:
            values = np.array([summary.per_run[str(run.path)][name] for run in members])
            row[f"{name}_mean"] = float(values.mean())
            row[f"{name}_std"] = float(values.std(ddof=1)) if len(values) > 1 else None
        summary.rows.append(row)
    return summary


def _cell(mean: float, std: float | None) -> str:
    digits = 2 if abs(mean) < 100 else 1
    return f"{mean:.{digits}f}" if std is None else f"{mean:.{digits}f} ± {std:.{digits}f}"


def summary_markdown(summary: AblationSummary) -> str:
    """The markdown table of a summary, with the runs it read."""
    columns = ["representation", "runs"] + [
        f"{title} ({unit})" for title, unit in STATISTICS.values()
    ]
    lines = [
        f"# {summary.experiment}: rotation error on {summary.test_samples} test samples",
        "",
        f"Loss: {summary.loss}. Each cell is the mean ± std over runs (seeds) of the run's "
        "statistic.",
        "",
        "| " + " | ".join(columns) + " |",
        "|" + "---|" * len(columns),
    ]
    for row in summary.rows:
        cells = [row["representation"], str(row["runs"])]
        cells += [_cell(row[f"{name}_mean"], row[f"{name}_std"]) for name in STATISTICS]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", f"Runs read ({len(summary.runs)}):", ""]
    lines += [f"- {run.path} ({run.representation}, seed {run.seed})" for run in summary.runs]
    if summary.skipped:
        lines += ["", f"Skipped, no {TEST_ERRORS_FILE} ({len(summary.skipped)}):", ""]
        lines += [f"- {path}" for path in summary.skipped]
    return "\n".join(lines) + "\n"


def _summary_csv(summary: AblationSummary) -> str:
    buffer = io.StringIO()
    fields = ["representation", "runs", "seeds"]
    fields += [f"{name}_{part}" for name in STATISTICS for part in ("mean", "std")]
    writer = csv.DictWriter(buffer, fieldnames=fields, lineterminator="\n")
    writer.writeheader()
    for row in summary.rows:
        writer.writerow({**row, "seeds": " ".join(map(str, row["seeds"]))})
    return buffer.getvalue()


def _summary_json(summary: AblationSummary) -> str:
    payload = {
        "experiment": summary.experiment,
        "loss": summary.loss,
        "test_samples": summary.test_samples,
        "units": {name: unit for name, (_, unit) in STATISTICS.items()},
        "rows": summary.rows,
        "runs": [
            {
                "path": str(run.path),
                "representation": run.representation,
                "seed": run.seed,
                **summary.per_run[str(run.path)],
            }
            for run in summary.runs
        ],
        "skipped": [str(path) for path in summary.skipped],
    }
    return json.dumps(payload, indent=2, allow_nan=False) + "\n"


def _figure_bytes(figure: Any) -> bytes:
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=120, bbox_inches="tight")
    return buffer.getvalue()


def _plots(summary: AblationSummary) -> tuple[bytes, bytes]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    representations = [row["representation"] for row in summary.rows]
    pooled = {
        name: np.concatenate([run.errors for run in summary.runs if run.representation == name])
        for name in representations
    }
    angles = {
        name: np.concatenate([run.gt_angles for run in summary.runs if run.representation == name])
        for name in representations
    }

    cdf, axis = plt.subplots(figsize=(6.4, 4.2))
    for name in representations:
        # Errors of exactly 0 have no place on a log axis; 1e-4 deg is far below any real error.
        degrees = np.sort(np.maximum(np.rad2deg(pooled[name]), 1e-4))
        axis.plot(degrees, np.arange(1, degrees.size + 1) / degrees.size, label=name)
    axis.set_xscale("log")
    axis.set_xlabel("rotation error (deg)")
    axis.set_ylabel("fraction of test samples with a smaller error")
    axis.set_title(f"{summary.experiment}: error CDF (all runs pooled)")
    axis.grid(True, which="both", alpha=0.3)
    axis.legend()
    cdf_png = _figure_bytes(cdf)
    plt.close(cdf)

    edges = np.linspace(0.0, 180.0, 19)
    centres = 0.5 * (edges[:-1] + edges[1:])
    versus, axis = plt.subplots(figsize=(6.4, 4.2))
    for index, name in enumerate(representations):
        degrees = np.rad2deg(pooled[name])
        bins = np.clip(np.digitize(np.rad2deg(angles[name]), edges) - 1, 0, len(centres) - 1)
        mean = np.array(
            [
                degrees[bins == b].mean() if np.any(bins == b) else np.nan
                for b in range(len(centres))
            ]
        )
        peak = np.array(
            [degrees[bins == b].max() if np.any(bins == b) else np.nan for b in range(len(centres))]
        )
        colour = f"C{index}"
        axis.plot(centres, np.maximum(mean, 1e-4), color=colour, label=f"{name} mean")
        axis.plot(
            centres, np.maximum(peak, 1e-4), color=colour, linestyle="--", label=f"{name} max"
        )
    axis.set_yscale("log")
    axis.set_xlabel("ground-truth rotation angle (deg)")
    axis.set_ylabel("rotation error (deg)")
    axis.set_title(f"{summary.experiment}: error against rotation angle (10 deg bins)")
    axis.grid(True, which="both", alpha=0.3)
    axis.legend(fontsize="small", ncol=2)
    versus_png = _figure_bytes(versus)
    plt.close(versus)
    return cdf_png, versus_png


def write_summary(summary: AblationSummary, output_dir: str | Path) -> dict[str, Path]:
    """Write summary.md, summary.csv, summary.json, error_cdf.png and error_vs_angle.png.

    Returns:
        the written paths by kind ("markdown", "csv", "json", "cdf", "error_vs_angle").
    """
    output_dir = Path(output_dir)
    cdf_png, versus_png = _plots(summary)
    return {
        "markdown": write_atomic(output_dir / "summary.md", summary_markdown(summary)),
        "csv": write_atomic(output_dir / "summary.csv", _summary_csv(summary)),
        "json": write_atomic(output_dir / "summary.json", _summary_json(summary)),
        "cdf": write_atomic(output_dir / "error_cdf.png", cdf_png),
        "error_vs_angle": write_atomic(output_dir / "error_vs_angle.png", versus_png),
    }


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: summarise the runs of a multirun directory."""
    parser = argparse.ArgumentParser(
        prog="python -m posenet.reports.ablation", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("directory", type=Path, help="a multirun directory of one ablation")
    parser.add_argument(
        "--output", type=Path, default=None, help="where to write (default: the directory)"
    )
    args = parser.parse_args(argv)
    try:
        runs, skipped = find_runs(args.directory)
        summary = summarize_runs(runs, skipped)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    paths = write_summary(summary, args.output or args.directory)
    print(summary_markdown(summary))
    for kind, path in paths.items():
        print(f"{kind}: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
