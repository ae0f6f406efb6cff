"""Depth-based refinement of instance-level poses with ICP.

The observed points (depth back-projected inside the predicted mask) are a partial view of the
object's surface, so they are registered onto the model, not the other way round: the source is
the observed cloud in the camera frame, the target a dense sample of the model surface in the CAD
frame with the mesh's exact normals, and the initial transform the inverse of the estimated pose.
Registering the full model onto a partial view instead would pair the unseen back of the object
with the visible front and pull the pose toward the camera.

Refinement runs :func:`posenet.geometry.icp.icp` (point-to-plane by default) for all objects of a
batch at once, through a coarse-to-fine schedule of correspondence distances, so that a fit a
centimetre off is captured first and then tightened. A refinement whose final fitness (share of
observed points within the last distance of the model) is below ``min_fitness`` is rejected and
the unrefined pose is kept, with a note saying why: a poor mask or an occluded object must not
turn a usable fit into a worse one.

Convention:
    Poses map CAD points to the camera, ``x = R p + t``. ICP's transform maps camera points onto
    the model, so the refined pose is its inverse.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
import trimesh

from posenet.geometry.icp import ICP_METHODS, icp

__all__ = ["IcpRefinement", "model_surface_samples", "refine_with_icp"]

# point_to_plane needs 6 pairs per update; fewer observed points cannot constrain a pose.
_MIN_OBSERVED = 6


@dataclass(frozen=True)
class IcpRefinement:
    """Refined poses of a batch of objects.

    Attributes:
        R: rotations, shape (B, 3, 3): refined where accepted, the initial ones elsewhere.
        t: translations, metres, shape (B, 3).
        accepted: whether the refinement was kept, shape (B,) bool.
        fitness: final share of observed points paired with the model, shape (B,).
        rmse: final root mean square distance of the pairs, metres, shape (B,).
        notes: why a refinement was rejected, None where accepted, length B.
    """

    R: np.ndarray
    t: np.ndarray
    accepted: np.ndarray
    fitness: np.ndarray
    rmse: np.ndarray
    notes: tuple[str | None, ...]


def model_surface_samples(
    mesh: trimesh.Trimesh, count: int, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Points sampled uniformly on a mesh's surface and the normals of their faces.

    Args:
        mesh: the model's mesh, CAD frame, metres.
        count: number of points.
        seed: seed of the sample.

    Returns:
        ``(points, normals)``, each shape (count, 3), float64; normals are unit length.
    """
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError("mesh: expected a trimesh.Trimesh with at least one face")
    if isinstance(count, bool) or int(count) != count or count < 1:
        raise ValueError(f"count: expected a positive integer, got {count!r}")
    points, faces = trimesh.sample.sample_surface(mesh, int(count), seed=seed)
    normals = np.asarray(mesh.face_normals, dtype=np.float64)[faces]
    return np.asarray(points, dtype=np.float64), normals


def _check_batch(name: str, clouds: Sequence[np.ndarray], count: int) -> list[np.ndarray]:
    if len(clouds) != count:
        raise ValueError(f"{name}: expected {count} clouds (one per pose), got {len(clouds)}")
    out = []
    for i, cloud in enumerate(clouds):
        cloud = np.asarray(cloud, dtype=np.float64)
        if cloud.ndim != 2 or cloud.shape[1] != 3:
            raise ValueError(f"{name}[{i}]: expected shape (N, 3), got {cloud.shape}")
        if not np.all(np.isfinite(cloud)):
            raise ValueError(f"{name}[{i}]: contains NaN or infinite values")
        out.append(cloud)
    return out


def _subsample(cloud: np.ndarray, max_points: int, rng: np.random.Generator) -> np.ndarray:
    if cloud.shape[0] <= max_points:
        return cloud
    return cloud[np.sort(rng.choice(cloud.shape[0], size=max_points, replace=False))]


def refine_with_icp(
    R: np.ndarray,
    t: np.ndarray,
    observed: Sequence[np.ndarray],
    model_points: Sequence[np.ndarray],
    model_normals: Sequence[np.ndarray],
    *,
    method: str = "point_to_plane",
    max_correspondence_distances: Sequence[float] = (0.02, 0.01, 0.005),
    max_iterations: int = 30,
    min_fitness: float = 0.3,
    max_points: int = 2000,
    seed: int = 0,
) -> IcpRefinement:
    """Refine instance-level poses against the observed depth.

    Args:
        R: initial rotations, shape (B, 3, 3).
        t: initial translations, metres, shape (B, 3).
        observed: per object, the camera points inside its predicted mask, shapes (N_i, 3).
        model_points: per object, points on its model's surface, CAD frame, shapes (M_i, 3).
        model_normals: their unit normals, shapes (M_i, 3).
        method: an ICP method of :data:`posenet.geometry.icp.ICP_METHODS`.
        max_correspondence_distances: the schedule of pair rejection distances, metres, from
            coarse to fine; ICP runs once per entry.
        max_iterations: ICP iterations per schedule entry.
        min_fitness: refinements whose final fitness is lower are rejected.
        max_points: observed clouds are subsampled (seeded) to at most this many points.
        seed: seed of the subsampling.

    Returns:
        the refined (or kept) poses.

    Raises:
        ValueError: wrong shapes, NaN values, unknown method or bad options.
    """
    if method not in ICP_METHODS:
        raise ValueError(
            f"method: unknown ICP method {method!r}; expected one of {list(ICP_METHODS)}"
        )
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if R.ndim != 3 or R.shape[1:] != (3, 3) or t.shape != (R.shape[0], 3):
        raise ValueError(f"R, t: expected shapes (B, 3, 3) and (B, 3), got {R.shape} and {t.shape}")
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
        raise ValueError(
            "R, t: expected finite initial poses (refine successful fits only), got NaN or inf"
        )
    schedule = [float(d) for d in max_correspondence_distances]
    if not schedule or not all(math.isfinite(d) and d > 0 for d in schedule):
        raise ValueError(
            f"max_correspondence_distances: expected positive distances in metres, got {schedule}"
        )
    if not 0.0 <= min_fitness <= 1.0:
        raise ValueError(f"min_fitness: expected a value in [0, 1], got {min_fitness!r}")
    if isinstance(max_points, bool) or int(max_points) != max_points or max_points < _MIN_OBSERVED:
        raise ValueError(f"max_points: expected an integer >= {_MIN_OBSERVED}, got {max_points!r}")
    count = R.shape[0]
    observed = _check_batch("observed", observed, count)
    model_points = _check_batch("model_points", model_points, count)
    model_normals = _check_batch("model_normals", model_normals, count)
    for i, (points, normals) in enumerate(zip(model_points, model_normals)):
        if points.shape != normals.shape:
            raise ValueError(
                f"model_normals[{i}]: expected the shape of model_points[{i}] {points.shape}, got "
                f"{normals.shape}"
            )

    refined_R, refined_t = R.copy(), t.copy()
    accepted = np.zeros(count, dtype=bool)
    fitness = np.zeros(count)
    rmse = np.full(count, np.nan)
    notes: list[str | None] = [None] * count
    rng = np.random.default_rng(seed)
    run = []
    for b in range(count):
        if observed[b].shape[0] < _MIN_OBSERVED:
            notes[b] = (
                f"too few observed depth points in the mask ({observed[b].shape[0]} < "
                f"{_MIN_OBSERVED})"
            )
        else:
            run.append(b)
    if run:
        # x_cam = R p + t  <=>  p = R^T x_cam - R^T t: the initial camera-to-model transform.
        init = np.zeros((len(run), 4, 4))
        init[:, :3, :3] = R[run].transpose(0, 2, 1)
        init[:, :3, 3] = -np.einsum("bji,bj->bi", R[run], t[run])
        init[:, 3, 3] = 1.0
        transform = torch.from_numpy(init)
        sources = [torch.from_numpy(_subsample(observed[b], int(max_points), rng)) for b in run]
        targets = [torch.from_numpy(model_points[b]) for b in run]
        normals = [torch.from_numpy(model_normals[b]) for b in run]
        for distance in schedule:
            result = icp(
                sources,
                targets,
                init=transform,
                method=method,
                max_iterations=max_iterations,
                max_correspondence_distance=distance,
                target_normals=normals,
            )
            transform = result.transform
        final = np.linalg.inv(transform.numpy())
        for k, b in enumerate(run):
            fitness[b] = float(result.fitness[k])
            rmse[b] = float(result.rmse[k])
            if fitness[b] < min_fitness:
                notes[b] = (
                    f"ICP fitness {fitness[b]:.3f} below min_fitness {min_fitness}; kept the "
                    "unrefined pose"
                )
                continue
            refined_R[b], refined_t[b] = final[k, :3, :3], final[k, :3, 3]
            accepted[b] = True
    return IcpRefinement(
        R=refined_R, t=refined_t, accepted=accepted, fitness=fitness, rmse=rmse, notes=tuple(notes)
    )
