"""Run the benchmarks in benchmarks/ and print their tables (``make bench``).

    python -m benchmarks.run [--quick] [--only fitting,icp] [--list]

A benchmark is a module ``benchmarks/bench_<name>.py`` that runs as
``python -m benchmarks.bench_<name> [options]``, prints markdown tables and writes
``benchmarks/results/<table>.json`` through :mod:`benchmarks.harness`. It declares
``QUICK_ARGS``, a literal tuple of the options of its smoke configuration, which ``--quick``
passes (the whole quick run takes about a minute on 2 cores), writing its JSON files to
``benchmarks/results/quick/`` so that they never replace full figures. Each benchmark runs in a
fresh interpreter, so that the threads, imports and memory of one do not change the figures of
the next; their output passes through as it comes. The exit status is 1 when any benchmark failed,
after all have run.
"""

from __future__ import annotations

import argparse
import ast
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

BENCHMARKS_DIR = Path(__file__).resolve().parent
PREFIX = "bench_"


def discover() -> dict[str, Path]:
    """Benchmark names (the module name without ``bench_``) and their files, sorted by name."""
    return {path.stem[len(PREFIX) :]: path for path in sorted(BENCHMARKS_DIR.glob(f"{PREFIX}*.py"))}


def quick_args(path: Path) -> tuple[str, ...]:
    """The ``QUICK_ARGS`` of a benchmark module, read from its source without importing it.

    Raises:
        ValueError: when the module has no literal ``QUICK_ARGS`` sequence of strings.
    """
    for node in ast.parse(path.read_text(), filename=str(path)).body:
        targets = node.targets if isinstance(node, ast.Assign) else [getattr(node, "target", None)]
        if any(isinstance(t, ast.Name) and t.id == "QUICK_ARGS" for t in targets) and node.value:
            value = ast.literal_eval(node.value)
            if isinstance(value, (tuple, list)) and all(isinstance(v, str) for v in value):
                return tuple(value)
    raise ValueError(f"{path}: expected a module-level QUICK_ARGS tuple of strings for --quick")


def select(available: Sequence[str], only: str | None) -> list[str]:
    """The benchmarks to run: all, or the comma-separated names in ``only``.

    Raises:
        ValueError: on a name that is not a benchmark (the message lists the valid ones).
    """
    if only is None:
        return list(available)
    names = [name.strip() for name in only.split(",") if name.strip()]
    unknown = [name for name in names if name not in available]
    if unknown or not names:
        raise ValueError(
            f"--only: expected comma-separated names from {', '.join(available)}, got {only!r}"
        )
    return names


def run(name: str, path: Path, args: Sequence[str], results: Path | None) -> tuple[int, float]:
    """Run one benchmark in a fresh interpreter; returns its exit status and wall seconds.

    ``results`` is where its JSON files go, None for :mod:`benchmarks.harness`'s default.
    """
    command = [sys.executable, "-m", f"benchmarks.{path.stem}", *args]
    print(f"\n# {name}: {' '.join(command[2:])}\n", flush=True)
    env = {**os.environ}
    env.setdefault("PYOPENGL_PLATFORM", "egl")
    env.setdefault("WANDB_MODE", "offline")
    if results is not None:
        env["POSENET_BENCHMARK_RESULTS"] = str(results)
    start = time.perf_counter()
    status = subprocess.run(command, cwd=BENCHMARKS_DIR.parent, env=env, check=False).returncode
    return status, time.perf_counter() - start


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="each benchmark's QUICK_ARGS")
    parser.add_argument("--only", help="comma-separated benchmark names (default: all)")
    parser.add_argument("--list", action="store_true", help="list the benchmarks and exit")
    args = parser.parse_args(argv)
    available = discover()
    if args.list:
        for name, path in available.items():
            print(f"{name}\t{path.relative_to(BENCHMARKS_DIR.parent)}")
        return 0
    try:
        names = select(list(available), args.only)
    except ValueError as error:
        parser.error(str(error))
    summary = []
    for name in names:
        try:
            options = quick_args(available[name]) if args.quick else ()
        except (ValueError, SyntaxError) as error:
            print(f"\n# {name}: not run: {error}", flush=True)
            summary.append((name, 1, 0.0))
            continue
        # Smoke figures must not replace the full ones.
        results = BENCHMARKS_DIR / "results" / "quick" if args.quick else None
        status, seconds = run(name, available[name], options, results)
        summary.append((name, status, seconds))
    print("\n# summary\n")
    for name, status, seconds in summary:
        print(f"- {name}: {'ok' if status == 0 else f'FAILED (exit {status})'}, {seconds:.1f} s")
    return int(any(status != 0 for _, status, _ in summary))


if __name__ == "__main__":
    sys.exit(main())
