"""ICP speed: posenet's batched torch ICP against open3d's registration, point-to-point and
point-to-plane.

    python -m benchmarks.bench_icp [--points 10000] [--iterations 30] [--clouds 1 32]
        [--repeats 5] [--threads 1] [--scaling-points 2500 10000 40000]
        [--scaling-clouds 1 8] [--devices cpu cuda]

Each problem refines a pose of a whole object model: the target is ``--points`` points sampled on
the surface of a procedural mug (about 11 cm across) with the exact mesh normals, the source an
independent sample of the same surface moved by a random rigid motion of 8 degrees and 1.5 cm
with 1 mm of noise; ICP starts at the identity with a 5 cm correspondence distance. Both sides run
exactly ``--iterations`` iterations (convergence thresholds of 0) on the same points and target
normals:

- posenet: :func:`posenet.geometry.icp.icp`, all clouds in one call (a KD-tree per cloud on the
  CPU, searched again only where a pair may have changed; brute-force neighbours on a GPU),
  float32;
- open3d: ``open3d.pipelines.registration.registration_icp`` called directly, once per cloud, in
  float64 (its KD-tree build and the point cloud conversions included, as posenet's).

``--threads`` sets torch's threads, the KD-tree query workers (posenet follows torch's thread
count) and ``OMP_NUM_THREADS`` for open3d. Times are medians over ``--repeats`` after a warm-up,
per cloud; rmse is the mean final inlier rmse over the clouds, in mm. A second table shows how the
time per cloud grows with the number of points and clouds.
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch
import trimesh
from scipy.spatial.transform import Rotation

from benchmarks.harness import (
    add_run_options,
    milliseconds_per_item,
    torch_devices,
    use_threads,
    write_report,
)
from posenet.assets.procedural import make_instance
from posenet.geometry.icp import icp

QUICK_ARGS = (
    "--points",
    "2000",
    "--iterations",
    "10",
    "--clouds",
    "1",
    "4",
    "--repeats",
    "1",
    "--scaling-points",
    "1000",
    "2000",
    "--scaling-clouds",
    "1",
    "4",
)
"""Options of the smoke configuration that ``python -m benchmarks.run --quick`` uses."""

METHODS = ("point_to_point", "point_to_plane")
MAX_DISTANCE = 0.05
NOISE = 0.001
DEGREES, METRES = 8.0, 0.015


@dataclass(frozen=True)
class Clouds:
    """ICP problems: B source clouds, their targets with normals, float64 numpy."""

    source: np.ndarray  # (B, N, 3)
    target: np.ndarray  # (B, N, 3)
    target_normals: np.ndarray  # (B, N, 3)


def make_clouds(clouds: int, points: int, seed: int) -> Clouds:
    """Surface samples of a mug, the sources displaced by a random rigid motion (see above)."""
    mesh = make_instance("mug", 0).mesh
    rng = np.random.default_rng(seed)
    sources, targets, normals = [], [], []
    for _ in range(clouds):
        target, faces = trimesh.sample.sample_surface(mesh, points, seed=rng)
        source = trimesh.sample.sample_surface(mesh, points, seed=rng)[0]
        axis, direction = rng.normal(size=(2, 3))
        rotation = Rotation.from_rotvec(
            np.deg2rad(DEGREES) * axis / np.linalg.norm(axis)
        ).as_matrix()
        shift = METRES * direction / np.linalg.norm(direction)
        source = source @ rotation.T + shift + NOISE * rng.normal(size=source.shape)
        sources.append(source)
        targets.append(target)
        normals.append(mesh.face_normals[faces])
    return Clouds(np.stack(sources), np.stack(targets), np.stack(normals))


@dataclass(frozen=True)
class Outcome:
    rmse: np.ndarray  # (B,) metres
    iterations: float  # mean iterations run, NaN where not reported


def _posenet_runner(
    clouds: Clouds, method: str, iterations: int, device: torch.device
) -> Callable[[], Outcome]:
    def tensor(value: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(value).to(device=device, dtype=torch.float32)

    source, target, normals = (
        tensor(clouds.source),
        tensor(clouds.target),
        tensor(clouds.target_normals),
    )

    def run() -> Outcome:
        result = icp(
            source,
            target,
            method=method,
            max_iterations=iterations,
            max_correspondence_distance=MAX_DISTANCE,
            tolerance=0.0,
            target_normals=normals if method == "point_to_plane" else None,
        )
        return Outcome(result.rmse.double().cpu().numpy(), float(result.iterations.double().mean()))

    return run


def _open3d_runner(clouds: Clouds, method: str, iterations: int) -> Callable[[], Outcome]:
    import open3d
    from open3d.pipelines import registration

    estimation = (
        registration.TransformationEstimationPointToPoint()
        if method == "point_to_point"
        else registration.TransformationEstimationPointToPlane()
    )
    criteria = registration.ICPConvergenceCriteria(
        relative_fitness=0.0, relative_rmse=0.0, max_iteration=iterations
    )

    def run() -> Outcome:
        rmse = []
        for source, target, normals in zip(clouds.source, clouds.target, clouds.target_normals):
            source_cloud = open3d.geometry.PointCloud(open3d.utility.Vector3dVector(source))
            target_cloud = open3d.geometry.PointCloud(open3d.utility.Vector3dVector(target))
            if method == "point_to_plane":
                target_cloud.normals = open3d.utility.Vector3dVector(normals)
            result = registration.registration_icp(
                source_cloud, target_cloud, MAX_DISTANCE, np.eye(4), estimation, criteria
            )
            rmse.append(result.inlier_rmse)
        return Outcome(np.array(rmse), float("nan"))

    return run


def _subset(clouds: Clouds, count: int) -> Clouds:
    return Clouds(clouds.source[:count], clouds.target[:count], clouds.target_normals[:count])


def comparison_rows(args: argparse.Namespace) -> list[list]:
    """One row per (method, clouds, implementation, device): time per cloud, ratio, rmse."""
    problems = make_clouds(max(args.clouds), args.points, seed=0)
    rows = []
    for method in METHODS:
        for count in args.clouds:
            clouds = _subset(problems, count)
            runners = [
                ("open3d", torch.device("cpu"), _open3d_runner(clouds, method, args.iterations))
            ]
            runners += [
                ("posenet", d, _posenet_runner(clouds, method, args.iterations, d))
                for d in torch_devices(args.devices)
            ]
            reference = None
            for name, device, runner in runners:
                outcome = runner()
                per_cloud_ms = milliseconds_per_item(runner, count, args.repeats, device)
                reference = per_cloud_ms if name == "open3d" else reference
                rows.append(
                    [
                        method,
                        count,
                        name,
                        str(device),
                        per_cloud_ms,
                        per_cloud_ms / reference,
                        "-" if math.isnan(outcome.iterations) else outcome.iterations,
                        1000.0 * float(outcome.rmse.mean()),
                    ]
                )
    return rows


def scaling_rows(args: argparse.Namespace) -> list[list]:
    """Time per cloud (ms) against points and clouds, for open3d and posenet on each device."""
    rows = []
    for points in args.scaling_points:
        problems = make_clouds(max(args.scaling_clouds), points, seed=points)
        for method in METHODS:
            row = [points, method]
            for count in args.scaling_clouds:
                clouds = _subset(problems, count)
                runner = _open3d_runner(clouds, method, args.iterations)
                row.append(milliseconds_per_item(runner, count, args.repeats))
            for device in torch_devices(args.devices):
                for count in args.scaling_clouds:
                    runner = _posenet_runner(
                        _subset(problems, count), method, args.iterations, device
                    )
                    row.append(milliseconds_per_item(runner, count, args.repeats, device))
            rows.append(row)
    return rows


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=10_000, help="points per cloud")
    parser.add_argument("--iterations", type=int, default=30)
    parser.add_argument("--clouds", type=int, nargs="+", default=[1, 32])
    parser.add_argument("--scaling-points", type=int, nargs="+", default=[2500, 10_000, 40_000])
    parser.add_argument("--scaling-clouds", type=int, nargs="+", default=[1, 8])
    add_run_options(parser)
    args = parser.parse_args(argv)
    settings = {
        **vars(args),
        **use_threads(args.threads),
        "posenet_dtype": "float32",
        "open3d_dtype": "float64",
        "max_correspondence_distance_m": MAX_DISTANCE,
        "noise_m": NOISE,
        "initial_error": f"{DEGREES} deg, {100 * METRES} cm",
    }
    write_report(
        "icp",
        [
            "method",
            "clouds",
            "implementation",
            "device",
            "ms/cloud",
            "time vs open3d",
            "iterations",
            "rmse mm",
        ],
        comparison_rows(args),
        settings=settings,
        target="point_to_plane on the CPU: posenet at least as fast as open3d for one cloud, "
        "at least 2x faster per cloud for 32 clouds (issue 17)",
    )
    columns = ["points", "method"] + [f"open3d ms/cloud, {c} clouds" for c in args.scaling_clouds]
    columns += [
        f"posenet {d} ms/cloud, {c} clouds"
        for d in torch_devices(args.devices)
        for c in args.scaling_clouds
    ]
    write_report(
        "icp_scaling",
        columns,
        scaling_rows(args),
        settings={**settings, "load_average": os.getloadavg()},
    )


if __name__ == "__main__":
    main()
