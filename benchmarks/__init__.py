"""Speed and accuracy benchmarks; `make bench` runs them all (python -m benchmarks.run).

Run as ``python -m benchmarks.<module> [--threads N]``, this package sets ``OMP_NUM_THREADS`` to
the benchmark's ``--threads`` (1 by default) before the benchmark imports anything: OpenMP
runtimes (torch's, open3d's) read it once, when the first library that uses one loads, so a value
set later (after ``import torch``) would leave open3d on every core while posenet runs on one.
"""

import os
import sys


def _threads(argv: list[str]) -> str:
    for k, arg in enumerate(argv):
        if arg == "--threads" and k + 1 < len(argv):
            return argv[k + 1]
        if arg.startswith("--threads="):
            return arg.split("=", 1)[1]
    return "1"


# While ``python -m`` locates the module, sys.argv[0] is "-m": only a benchmark run is pinned,
# never a process that merely imports the package (the tests).
if sys.argv and sys.argv[0] == "-m":
    os.environ["OMP_NUM_THREADS"] = _threads(sys.argv)
