"""Grasp synthesis speed: labelled candidates per second per mesh, and the cost of each check.

    python -m benchmarks.bench_grasp [--candidates 1000] [--repeats 3] [--threads 0]

For each mesh (trimesh primitives and instance 0 of each procedural category) and mode, the
median wall time of ``synthesize_grasps`` (sampling, ray casting, contact re-cast, friction,
fast collisions, emptiness) for ``--candidates`` grasps, the rate, the share of successful
candidates at mu = 0.4 and 1.2, and the share rejected by each condition (a candidate can fail
several): not in force closure at mu = 0.4, gripper in the object, gripper below the support
plane, empty, and the success share without the plane (a free-floating object). A second table
times the fast and the exact collision check and their agreement on the same 1,000 candidates.
The issue's target: at least 1,000 labelled candidates per mesh in under 5 s on 2 CPU cores.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch
import trimesh

from benchmarks.harness import time_call, write_report
from posenet.assets.categories import CATEGORIES
from posenet.assets.procedural import make_instance
from posenet.grasp.collision import collides_exact, collides_fast
from posenet.grasp.synthesis import synthesize_grasps
from posenet.grasp.target import GraspTarget

QUICK_ARGS = ("--candidates", "50", "--repeats", "1")
"""Options of the smoke configuration that ``python -m benchmarks.run --quick`` uses."""


def _meshes() -> dict[str, trimesh.Trimesh]:
    meshes = {
        "box 4x6x3 cm": trimesh.creation.box(extents=(0.04, 0.06, 0.03)),
        "cylinder r3 h10 cm": trimesh.creation.cylinder(radius=0.03, height=0.1, sections=64),
        "capsule r2 h8 cm": trimesh.creation.capsule(height=0.08, radius=0.02),
    }
    for name in CATEGORIES.values():
        meshes[f"{name}_0000"] = make_instance(name, 0).mesh
    return meshes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--candidates", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--threads", type=int, default=0, help="torch threads (0: leave torch's default)"
    )
    args = parser.parse_args()
    if args.threads > 0:
        torch.set_num_threads(args.threads)

    rows = []
    check_rows = []
    for name, mesh in _meshes().items():
        target = GraspTarget(mesh)
        for mode in ("6dof", "topdown"):
            grasps = synthesize_grasps(target, args.candidates, mode=mode, seed=0)
            cpu = time.process_time()
            seconds = time_call(
                lambda target=target, mode=mode: synthesize_grasps(
                    target, args.candidates, mode=mode, seed=0
                ),
                repeats=args.repeats,
            )
            cpu = (time.process_time() - cpu) / (args.repeats + 1)
            success = grasps.success([0.4, 1.2]).mean(axis=0)
            rows.append(
                [
                    name,
                    len(mesh.faces),
                    len(target.points),
                    mode,
                    len(grasps),
                    seconds,
                    cpu,
                    len(grasps) / seconds,
                    float(success[0]),
                    float(success[1]),
                    float(np.mean(grasps.mu_min > 0.4)),
                    float(np.mean(grasps.collision_object)),
                    float(np.mean(grasps.collision_plane)),
                    float(np.mean(grasps.empty)),
                    float(grasps.success([0.4], use_plane=False).mean()),
                ]
            )
        grasps = synthesize_grasps(target, args.candidates, seed=0, plane=None)
        arrays = (target, grasps.poses, grasps.widths, grasps.depths, grasps.gripper)
        fast_seconds = time_call(lambda arrays=arrays: collides_fast(*arrays), repeats=args.repeats)
        exact_seconds = time_call(lambda arrays=arrays: collides_exact(*arrays), repeats=1)
        agreement = float(np.mean(collides_fast(*arrays).object == collides_exact(*arrays).object))
        check_rows.append([name, len(grasps), fast_seconds, exact_seconds, agreement])

    write_report(
        "grasp_synthesis",
        [
            "mesh",
            "faces",
            "dense points",
            "mode",
            "candidates",
            "wall s",
            "cpu s",
            "candidates/s",
            "success@0.4",
            "success@1.2",
            "not FC@0.4",
            "object hit",
            "plane hit",
            "empty",
            "success@0.4 no plane",
        ],
        rows,
        settings={
            "candidates": args.candidates,
            "repeats": args.repeats,
            "torch_threads": torch.get_num_threads(),
            "load_average": os.getloadavg(),
        },
    )
    write_report(
        "grasp_collision_checks",
        ["mesh", "grasps", "fast s", "exact s", "agreement"],
        check_rows,
        settings={
            "repeats": args.repeats,
            "torch_threads": torch.get_num_threads(),
            "load_average": os.getloadavg(),
        },
    )


if __name__ == "__main__":
    main()
