"""What every benchmark shares: machine description, robust timing, and the report format.

Each benchmark prints a markdown table and writes a JSON to docs/results/benchmarks/ (committed;
``python -m benchmarks.publish`` renders them as docs/results/benchmarks.md) holding the commit,
the command, the machine (CPU model, core count, GPU), library versions, and every figure as the
median of several repetitions after a warm-up.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

from posenet.atomic_io import write_atomic

# The committed results (benchmarks.publish renders them into docs/results/benchmarks.md);
# POSENET_BENCHMARK_RESULTS redirects them (benchmarks.run --quick writes to the git-ignored
# benchmarks/results/quick).
RESULTS_DIR = Path(
    os.environ.get(
        "POSENET_BENCHMARK_RESULTS",
        Path(__file__).resolve().parents[1] / "docs" / "results" / "benchmarks",
    )
)
SCRATCH_DIR = Path(__file__).resolve().parent / "results"
"""Git-ignored room for what a benchmark makes on the way (datasets, training runs)."""
_LIBRARIES = (
    "torch",
    "numpy",
    "scipy",
    "open3d",
    "opencv-python-headless",
    "pyrender",
    "trimesh",
    "roma",
    "lightning",
)


def machine_info() -> dict[str, Any]:
    """CPU model, core count, GPU (if any) and library versions of this run."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    gpu = None
    try:
        import torch

        if torch.cuda.is_available():
            gpu = torch.cuda.get_device_name(0)
        threads = torch.get_num_threads()
    except ImportError:
        threads = None
    versions = {}
    for lib in _LIBRARIES:
        try:
            versions[lib] = metadata.version(lib)
        except metadata.PackageNotFoundError:
            versions[lib] = None
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "torch_threads": threads,
        "gpu": gpu,
        "python": platform.python_version(),
        "versions": versions,
    }


def git_commit() -> str | None:
    """The checked-out commit of the repository (with ``-dirty`` when it has changes), or None."""
    root = Path(__file__).resolve().parents[1]
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None
    return commit + ("-dirty" if dirty else "")


def command_line() -> str:
    """The command that runs this process, as a user would type it (``python -m module ...``)."""
    main = sys.modules.get("__main__")
    spec = getattr(main, "__spec__", None)
    program = (
        f"python -m {spec.name}" if spec is not None and spec.name else f"python {sys.argv[0]}"
    )
    return " ".join([program, *sys.argv[1:]])


def time_call(
    fn: Callable[[], Any], repeats: int = 5, warmup: int = 1, sync: Callable[[], None] | None = None
) -> float:
    """Median wall time of ``fn()`` in seconds over ``repeats`` runs after ``warmup`` runs.

    Args:
        fn: the work to time; its result is discarded.
        repeats: timed repetitions (the median is robust to a stray slow run).
        warmup: untimed runs first (caches, lazy initialisation, JIT).
        sync: called after each run before the clock stops (e.g. torch.cuda.synchronize).
    """
    if repeats < 1:
        raise ValueError(f"repeats: expected >= 1, got {repeats}")
    for _ in range(warmup):
        fn()
        if sync is not None:
            sync()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        if sync is not None:
            sync()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def milliseconds_per_item(
    fn: Callable[[], Any], items: int, repeats: int, device: Any = "cpu"
) -> float:
    """Median wall time of ``fn()`` (:func:`time_call`, one warm-up) per item, milliseconds.

    Args:
        fn: the work to time, covering ``items`` objects, clouds or samples at once.
        items: how many the work covers.
        repeats: timed repetitions.
        device: the torch device ``fn`` runs on (GPU work is synchronised before the clock stops).
    """
    return 1000.0 * time_call(fn, repeats=repeats, sync=synchronizer(device)) / items


def markdown_table(columns: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A markdown table; floats are printed with 4 significant digits."""

    def cell(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)

    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def write_report(
    name: str,
    columns: Sequence[str],
    rows: Sequence[Sequence[Any]],
    directory: Path | None = None,
    **extra: Any,
) -> Path:
    """Print the table and write ``<directory>/<name>.json`` (atomically).

    Args:
        name: the benchmark's name, also the JSON's file name.
        columns: column headers.
        rows: one sequence per row, in column order.
        directory: where the JSON goes; None: :data:`RESULTS_DIR`.
        extra: more JSON-serialisable fields (settings, notes, title).

    Returns:
        the path of the JSON file.
    """
    table = markdown_table(columns, rows)
    print(f"\n## {name}\n\n{table}\n")
    path = (RESULTS_DIR if directory is None else Path(directory)) / f"{name}.json"
    payload = {
        "name": name,
        "commit": git_commit(),
        "command": command_line(),
        "machine": machine_info(),
        "columns": list(columns),
        "rows": [list(r) for r in rows],
        "table": table,
        **extra,
    }
    return write_atomic(path, json.dumps(payload, indent=2, default=str))


def torch_devices(names: Sequence[str]) -> list[Any]:
    """The torch devices among ``names`` ("cpu", "cuda") that this machine has, in order."""
    import torch

    available = {"cpu": True, "cuda": torch.cuda.is_available()}
    return [torch.device(name) for name in names if available.get(name, False)]


def synchronizer(device: Any) -> Callable[[], None] | None:
    """What :func:`time_call` needs as ``sync`` to time work on ``device`` (None on the CPU)."""
    import torch

    return torch.cuda.synchronize if torch.device(device).type == "cuda" else None


def use_threads(threads: int) -> dict[str, Any]:
    """Run torch on ``threads`` threads; returns the settings to record with the figures.

    OpenMP libraries (open3d) read ``OMP_NUM_THREADS`` when their runtime starts, which is
    before this call in a benchmark that imports torch at the top: the ``benchmarks`` package
    sets it from ``--threads`` when a benchmark starts (:mod:`benchmarks`). The value in effect
    is recorded, so a figure says what open3d ran on.

    Raises:
        ValueError: ``threads`` below 1.
    """
    import torch

    if threads < 1:
        raise ValueError(f"threads: expected >= 1, got {threads}")
    torch.set_num_threads(threads)
    return {
        "torch_threads": torch.get_num_threads(),
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
        "load_average": os.getloadavg(),
    }


def add_run_options(parser: Any) -> None:
    """The options every timing benchmark takes: --repeats, --threads and --devices."""
    parser.add_argument("--repeats", type=int, default=5, help="timed runs after one warm-up")
    parser.add_argument("--threads", type=int, default=1, help="torch and OpenMP threads")
    parser.add_argument(
        "--devices",
        nargs="+",
        default=["cpu", "cuda"],
        choices=["cpu", "cuda"],
        help="torch devices to run on (cuda only where available)",
    )
