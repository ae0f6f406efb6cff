"""Keep the figures of one evaluation or ablation run as a record of docs/results/evaluations/.

    python -m benchmarks.record_run outputs/eval/<run> --name coords \\
        --title "python train.py experiment=coords, then eval.py on its last checkpoint" \\
        --command "python train.py experiment=coords && python eval.py ckpt_path=..." \\
        --wall train=2790 eval=160 --notes "quiet machine"
    python -m benchmarks.record_run multirun/rotation_sanity/<date_time> --name rotation_sanity ...
    python -m benchmarks.publish     # then render docs/results/evaluations.md from the records

The run folder is either an ``eval.py`` output (``metrics.json`` and ``metrics.md``) or an
ablation summary (``summary.json`` and ``summary.md`` of ``python -m posenet.reports.ablation``).
The record holds the table of the markdown file (without its settings list, which the record's
``command`` replaces), the machine-readable figures of the JSON file (``summary``, ``per_class``
or ``per_object``, ``timing``) and how they were made: ``commit``, ``command``, ``machine``,
``wall_seconds`` and ``notes``. The commit defaults to the checked-out one; name it
(``--commit``) when the run was made on an earlier one.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from benchmarks.harness import git_commit, machine_info
from posenet.atomic_io import write_atomic

__all__ = ["EVALUATIONS_DIR", "build_record", "markdown_body"]

EVALUATIONS_DIR = Path(__file__).resolve().parents[1] / "docs" / "results" / "evaluations"
_KEPT = (
    "level",
    "summary",
    "per_class",
    "per_object",
    "num_ground_truths",
    "timing",
    "grasp",
    "experiment",
    "loss",
    "test_samples",
    "units",
    "rows",
)
"""The entries of a run's JSON file a record keeps (those present)."""


def markdown_body(text: str) -> str:
    """A run's markdown report without its title and settings list: the lines from the first
    that is neither a heading, a ``- key: value`` item nor blank, up to an ablation summary's
    list of run folders (``Runs read``; the record's ``source`` names the folder)."""
    lines = text.splitlines()
    start = next(
        (i for i, line in enumerate(lines) if line.strip() and not line.startswith(("#", "- "))),
        len(lines),
    )
    end = next(
        (i for i, line in enumerate(lines) if i > start and line.startswith("Runs read")),
        len(lines),
    )
    return "\n".join(lines[start:end]).strip()


def _run_files(run: Path) -> tuple[Path, Path]:
    for stem in ("metrics", "summary"):
        json_path, md_path = run / f"{stem}.json", run / f"{stem}.md"
        if json_path.is_file() and md_path.is_file():
            return json_path, md_path
    raise ValueError(
        f"run: {str(run)!r} holds neither metrics.json and metrics.md (an eval.py output) nor "
        "summary.json and summary.md (python -m posenet.reports.ablation)"
    )


def _wall_seconds(items: list[str]) -> dict[str, float]:
    wall = {}
    for item in items:
        stage, _, value = item.partition("=")
        try:
            wall[stage] = float(value)
        except ValueError:
            stage = ""
        if not stage:
            raise ValueError(f"--wall: expected stage=seconds (e.g. train=1203), got {item!r}")
    return wall


def build_record(
    run: str | Path,
    name: str,
    title: str,
    command: str,
    notes: str = "",
    wall_seconds: dict[str, float] | None = None,
    commit: str | None = None,
) -> dict[str, Any]:
    """The record of one run folder (see the module docstring).

    Raises:
        ValueError: a folder without a run's files, or a JSON file that does not parse (both
            name the path).
    """
    run = Path(run)
    json_path, md_path = _run_files(run)
    try:
        figures = json.loads(json_path.read_text())
    except json.JSONDecodeError as error:
        raise ValueError(
            f"{json_path}: not valid JSON ({error.msg}, line {error.lineno})"
        ) from None
    table = markdown_body(md_path.read_text())
    if not table:
        raise ValueError(f"{md_path}: no table after the settings")
    record: dict[str, Any] = {
        "name": name,
        "title": title,
        "commit": commit or git_commit(),
        "command": command,
        "machine": machine_info(),
        "wall_seconds": dict(wall_seconds or {}),
        "notes": notes,
        "table": table,
        "source": str(run),
    }
    if isinstance(figures, dict):
        record.update({key: figures[key] for key in _KEPT if key in figures})
    return record


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.record_run", description=__doc__.splitlines()[0]
    )
    parser.add_argument("run", type=Path, help="an eval.py output or an ablation summary folder")
    parser.add_argument("--name", required=True, help="the record's name and file name")
    parser.add_argument("--title", required=True, help="one sentence: what was run")
    parser.add_argument("--command", required=True, help="the commands that made the run")
    parser.add_argument("--notes", default="", help="load, caveats, what the figures mean")
    parser.add_argument("--wall", nargs="*", default=[], help="stage=seconds, e.g. train=1203")
    parser.add_argument("--commit", default=None, help="the run's commit (default: HEAD)")
    parser.add_argument("--output", type=Path, default=EVALUATIONS_DIR, help="records folder")
    args = parser.parse_args(argv)
    try:
        record = build_record(
            args.run,
            args.name,
            args.title,
            args.command,
            notes=args.notes,
            wall_seconds=_wall_seconds(args.wall),
            commit=args.commit,
        )
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    path = write_atomic(args.output / f"{args.name}.json", json.dumps(record, indent=1))
    print(f"wrote {path}; run python -m benchmarks.publish to render the page")
    return 0


if __name__ == "__main__":
    sys.exit(main())
