"""Dataset generation speed: samples per second with all labels written, and where the time goes.

    python -m benchmarks.bench_data_generation [--short 12] [--long 60] [--workers 1 2]

The scenes are the issue's: 640x480 tabletop scenes of 5 labelled objects (plus 0-2 distractors)
of the six NOCS categories, every label written to disk (rgb.png, labels.npz, meta.json), with
both antialiasing modes of the lit pass (``render.antialiasing``: edges, the default, and msaa). The
procedural pool is 8 train + 2 held-out instances per category, so that every worker has met
most models before the timed part (a model's first appearance costs a one-off ~15 ms of
crease-aware normals).

Throughput is the marginal rate between a short and a long run into fresh directories,
``(long - short) / (t_long - t_short)``: it excludes the start of the worker processes and the
warm-up of their caches, which a real run of thousands of scenes pays once. The end-to-end rate
of the long run is reported beside it. The CPU time of the process and its workers gives the
marginal CPU milliseconds per sample, and from it the rate the same work reaches when
``min(workers, cores)`` cores are free for it ("samples/s on free cores"): on a machine shared
with other jobs the wall-clock rates fall, the CPU time per sample much less. A second table
profiles one process: CPU milliseconds per scene in each stage.

The load average before and after each run is recorded.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import tempfile
import time
from collections import defaultdict
from pathlib import Path

from benchmarks.harness import write_report
from posenet.data import generate as generate_module
from posenet.data import scene_format, synthesis
from posenet.data.generate import generate_dataset, load_dataset_config

QUICK_ARGS = (
    "--short",
    "2",
    "--long",
    "4",
    "--workers",
    "1",
    "--profile-scenes",
    "2",
    "--profile-warmup",
    "1",
)
"""Options of the smoke configuration that ``python -m benchmarks.run --quick`` uses."""


def benchmark_config(antialiasing: str = "edges") -> dict:
    config = load_dataset_config("nocs")
    config["models"].update(train_instances=8, test_instances=2)
    config["scene"].update(num_objects=[5, 5])
    config["render"] = {"antialiasing": antialiasing}
    return config


def _cpu_seconds() -> float:
    """CPU time of this process and of its finished children (the pool's workers)."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


def _run(config: dict, root: Path, num_scenes: int, workers: int) -> tuple[float, float]:
    """Wall and CPU seconds to render ``num_scenes`` scenes into ``root`` (models written)."""
    start, cpu = time.perf_counter(), _cpu_seconds()
    generate_dataset(config, root, num_scenes=num_scenes, seed=0, workers=workers, progress=False)
    return time.perf_counter() - start, _cpu_seconds() - cpu


def throughput(config: dict, workers: int, short: int, long: int, scratch: Path) -> dict:
    template = scratch / "template"
    if not template.exists():
        # Models and dataset.json once; every timed run starts from a copy without scenes.
        generate_dataset(config, template, num_scenes=1, seed=0, progress=False)
        shutil.rmtree(template / "scenes")
    times, cpu = {}, {}
    load = [os.getloadavg()[0]]
    for count in (short, long):
        root = scratch / f"w{workers}_{count}"
        shutil.rmtree(root, ignore_errors=True)
        shutil.copytree(template, root)
        times[count], cpu[count] = _run(config, root, count, workers)
        load.append(os.getloadavg()[0])
        shutil.rmtree(root)
    cpu_per_sample = (cpu[long] - cpu[short]) / (long - short)
    return {
        "marginal": (long - short) / max(times[long] - times[short], 1e-9),
        "end_to_end": long / times[long],
        "cpu_ms": 1000.0 * cpu_per_sample,
        "capacity": min(workers, os.cpu_count() or 1) / cpu_per_sample,
        "load": max(load),
    }


def stage_profile(config: dict, scenes: int, warmup: int, scratch: Path) -> dict[str, float]:
    """CPU milliseconds per scene in each stage, in this process (LP_NUM_THREADS=0, as workers)."""
    root = scratch / "profile"
    generate_dataset(config, root, num_scenes=1, seed=0, progress=False)
    job = generate_module._SceneJob(root)
    renderer = synthesis.shared_renderer()
    totals: dict[str, float] = defaultdict(float)

    def timed(owner, name, key):
        original = getattr(owner, name)

        def wrapper(*args, **kwargs):
            start = time.process_time()
            try:
                return original(*args, **kwargs)
            finally:
                totals[key] += time.process_time() - start

        setattr(owner, name, wrapper)
        return original

    originals = [
        (
            synthesis,
            "sample_scene",
            timed(synthesis, "sample_scene", "scene sampling + randomisation"),
        ),
        (
            synthesis,
            "compute_labels",
            timed(synthesis, "compute_labels", "labels (coords, boxes, handles)"),
        ),
        (renderer, "render_labels", timed(renderer, "render_labels", "label pass + amodal passes")),
        (renderer, "render_rgb", timed(renderer, "render_rgb", "lit pass + compositing")),
        (scene_format, "write_png", timed(scene_format, "write_png", "rgb.png encoding")),
        (scene_format, "write_npz", timed(scene_format, "write_npz", "labels.npz writing")),
    ]
    try:
        for index in range(1, 1 + warmup):  # meet most models: fill the mesh caches
            job(index)
        totals.clear()
        start = time.process_time()
        for index in range(100, 100 + scenes):
            job(index)
        totals["total"] = time.process_time() - start
    finally:
        for owner, name, original in originals:
            setattr(owner, name, original)
    return {k: 1000.0 * v / scenes for k, v in totals.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--short", type=int, default=20, help="scenes of the short run")
    parser.add_argument("--long", type=int, default=100, help="scenes of the long run")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument(
        "--antialiasing",
        nargs="+",
        default=["edges", "msaa"],
        help="lit-pass modes to time; the stage profile uses the first",
    )
    parser.add_argument("--profile-scenes", type=int, default=20)
    parser.add_argument("--profile-warmup", type=int, default=20)
    args = parser.parse_args()
    os.environ.setdefault("LP_NUM_THREADS", "0")
    with tempfile.TemporaryDirectory(prefix="posenet-bench-") as tmp:
        rows = []
        for antialiasing in args.antialiasing:
            scratch = Path(tmp) / antialiasing
            scratch.mkdir()
            for workers in args.workers:
                result = throughput(
                    benchmark_config(antialiasing), workers, args.short, args.long, scratch
                )
                rows.append(
                    [
                        antialiasing,
                        workers,
                        result["marginal"],
                        result["end_to_end"],
                        result["cpu_ms"],
                        result["capacity"],
                        result["load"],
                    ]
                )
        write_report(
            "data_generation",
            [
                "antialiasing",
                "workers",
                "samples/s (steady)",
                "samples/s (end to end)",
                "CPU ms per sample",
                "samples/s on free cores",
                "max load average",
            ],
            rows,
            settings={
                "image_size": [480, 640],
                "objects": 5,
                "distractors": [0, 2],
                "short": args.short,
                "long": args.long,
                "cpu_count": os.cpu_count(),
            },
            target="at least 20 samples/s with workers=2 on 2 cores",
        )
        profile = stage_profile(
            benchmark_config(args.antialiasing[0]),
            args.profile_scenes,
            args.profile_warmup,
            Path(tmp),
        )
        write_report(
            "data_generation_stages",
            ["stage", "CPU ms per scene"],
            [[k, v] for k, v in profile.items()],
            settings={
                "scenes": args.profile_scenes,
                "warmup": args.profile_warmup,
                "antialiasing": args.antialiasing[0],
                "load_average": os.getloadavg()[0],
            },
        )


if __name__ == "__main__":
    main()
