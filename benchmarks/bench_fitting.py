"""Pose fitting speed and accuracy: posenet's batched RANSAC-Umeyama against a per-object numpy
implementation of the same algorithm and against open3d.

    python -m benchmarks.bench_fitting [--objects 1 16 64] [--points 2000] [--outliers 0.3]
        [--repeats 5] [--threads 1] [--scaling-points 500 2000 8000] [--scaling-objects 1 16 64]
        [--devices cpu cuda]

The problems are NOCS fits: ``src`` uniform in the NOCS cube minus 0.5, ``dst = s R src + t`` in
metres (s, the box diagonal, in [0.1, 0.4] m; t about 1 m in front of the camera) with 2 mm of
Gaussian noise, and a share ``--outliers`` of ``dst`` replaced by gross depth outliers anywhere in a
60 cm box around the object. Three fits of the corrected RANSAC-Umeyama (SPD): 5-point samples, an
inlier threshold of 0.1 x model diameter x hypothesis scale (the diameter estimated as twice the
largest distance from the centroid of ``src``), most inliers wins, adaptive stop at 0.99 with at
most 128 hypotheses, refit on the inliers:

- posenet: :func:`posenet.geometry.ransac.ransac_umeyama` on all objects in one call, float32;
- numpy: :func:`numpy_ransac_umeyama` below, the straightforward per-object loop over hypotheses
  a user would write (np.linalg.svd, squared residuals against the squared threshold), float64;
  it stops after the exact number of hypotheses the confidence needs, posenet at the first chunk
  of 32 past it;
- open3d: ``registration_ransac_based_on_correspondence`` with
  ``TransformationEstimationPointToPoint(with_scaling=True)``, 5-point samples and
  ``RANSACConvergenceCriteria(128, 0.99)``. Its threshold is a fixed distance, so it is given
  0.1 x diameter x the true scale (an advantage: the others use the hypothesis' scale).

``--threads`` sets torch's threads and ``OMP_NUM_THREADS`` for open3d's OpenMP loop; numpy's fits
are single-threaded. The default of one thread compares the implementations per core. With two
threads on a 2-core machine that other jobs share, every parallel region of torch or OpenMP waits
for a second core (a scheduler time slice, milliseconds), which dominates small fits.

Times are medians over ``--repeats`` after a warm-up, per object; errors are medians over the
objects of the rotation angle (degrees), the translation (mm) and the relative scale (%). The row
"umeyama on the true inliers" is the accuracy the noise allows (no timing): RANSAC fits at that
level differ from each other only by which hypothesis won. A second table shows how the time per
object grows with the number of points and objects.
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from benchmarks.harness import (
    add_run_options,
    milliseconds_per_item,
    torch_devices,
    use_threads,
    write_report,
)
from posenet.geometry.ransac import SAMPLE_SIZE, ransac_umeyama
from posenet.geometry.rotations import random_rotations
from posenet.metrics.pose import rotation_error

QUICK_ARGS = (
    "--objects",
    "1",
    "8",
    "--points",
    "500",
    "--repeats",
    "1",
    "--scaling-points",
    "250",
    "500",
    "--scaling-objects",
    "1",
    "8",
)
"""Options of the smoke configuration that ``python -m benchmarks.run --quick`` uses."""

THRESHOLD = 0.1
CONFIDENCE = 0.99
MAX_ITERATIONS = 128
MIN_INLIER_RATIO = 0.1
NOISE = 0.002
OUTLIER_BOX = 0.6
NUMPY_SCALING_OBJECTS = 8


@dataclass(frozen=True)
class Problems:
    """A batch of fitting problems with their ground truth, float64 numpy."""

    src: np.ndarray  # (B, N, 3)
    dst: np.ndarray  # (B, N, 3)
    scale: np.ndarray  # (B,)
    R: np.ndarray  # (B, 3, 3)
    t: np.ndarray  # (B, 3)
    outliers: np.ndarray  # (B, N) bool, the replaced points

    def first(self, count: int) -> Problems:
        """The first ``count`` problems."""
        fields = (self.src, self.dst, self.scale, self.R, self.t, self.outliers)
        return Problems(*(value[:count] for value in fields))


@dataclass(frozen=True)
class Fits:
    """Fitted similarities of a batch, NaN where a fit failed."""

    scale: np.ndarray
    R: np.ndarray
    t: np.ndarray
    success: np.ndarray
    hypotheses: float  # mean hypotheses drawn per object, NaN where unknown


def make_problems(objects: int, points: int, outlier_ratio: float, seed: int) -> Problems:
    """NOCS-like correspondences with gross outliers (see the module docstring)."""
    gen = torch.Generator().manual_seed(seed)
    R = random_rotations(objects, generator=gen, dtype=torch.float64)
    scale = 0.1 + 0.3 * torch.rand(objects, generator=gen, dtype=torch.float64)
    t = 0.1 * torch.randn(objects, 3, generator=gen, dtype=torch.float64)
    t[:, 2] += 1.0
    src = torch.rand(objects, points, 3, generator=gen, dtype=torch.float64) - 0.5
    dst = scale[:, None, None] * src @ R.transpose(-1, -2) + t[:, None, :]
    dst += NOISE * torch.randn(dst.shape, generator=gen, dtype=torch.float64)
    outliers = torch.rand(objects, points, generator=gen) < outlier_ratio
    box = OUTLIER_BOX * (torch.rand(dst.shape, generator=gen, dtype=torch.float64) - 0.5)
    dst = torch.where(outliers[..., None], t[:, None, :] + box, dst)
    return Problems(src.numpy(), dst.numpy(), scale.numpy(), R.numpy(), t.numpy(), outliers.numpy())


def _numpy_umeyama(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray] | None:
    """Umeyama's similarity ``dst ~ s R src + t``; None when the points do not fix a rotation."""
    src_mean, dst_mean = src.mean(0), dst.mean(0)
    src_centred, dst_centred = src - src_mean, dst - dst_mean
    U, D, Vt = np.linalg.svd(dst_centred.T @ src_centred / len(src))
    if D[1] <= 1e-9 * D[0]:
        return None
    sign = np.ones(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        sign[2] = -1.0
    R = (U * sign) @ Vt
    scale = float((D * sign).sum() / (src_centred**2).sum(1).mean())
    return scale, R, dst_mean - scale * R @ src_mean


def numpy_ransac_umeyama(
    src: np.ndarray, dst: np.ndarray, rng: np.random.Generator
) -> tuple[float, np.ndarray, np.ndarray, bool, int]:
    """The corrected RANSAC-Umeyama for one object, as a user would write it with numpy.

    Args:
        src: NOCS coordinates minus 0.5, shape (N, 3).
        dst: camera points, shape (N, 3).
        rng: random generator for the samples.

    Returns:
        scale, R (3, 3), t (3,), success, hypotheses drawn.
    """
    n = len(src)
    diameter = 2.0 * math.sqrt(((src - src.mean(0)) ** 2).sum(1).max())
    best_count, best_residual, best_inliers = -1, math.inf, None
    needed, drawn = MAX_ITERATIONS, 0
    while drawn < needed:
        drawn += 1
        sample = rng.choice(n, SAMPLE_SIZE, replace=False)
        fit = _numpy_umeyama(src[sample], dst[sample])
        if fit is None:
            continue
        scale, R, t = fit
        squared = ((scale * src @ R.T + t - dst) ** 2).sum(1)
        inliers = squared < (THRESHOLD * diameter * scale) ** 2
        count = int(inliers.sum())
        residual = float(squared[inliers].sum())
        if count > best_count or (count == best_count and residual < best_residual):
            best_count, best_residual, best_inliers = count, residual, inliers
            p_good = (count / n) ** SAMPLE_SIZE
            if p_good >= 1.0:
                needed = 1
            elif p_good > 0.0:
                needed = min(
                    MAX_ITERATIONS, math.ceil(math.log(1 - CONFIDENCE) / math.log1p(-p_good))
                )
    fit = None if best_inliers is None else _numpy_umeyama(src[best_inliers], dst[best_inliers])
    if fit is None:
        return math.nan, np.full((3, 3), math.nan), np.full(3, math.nan), False, drawn
    return (*fit, best_count / n >= MIN_INLIER_RATIO, drawn)


def _numpy_fitter(problems: Problems) -> Callable[[], Fits]:
    def fit() -> Fits:
        rng = np.random.default_rng(0)
        fits = [numpy_ransac_umeyama(s, d, rng) for s, d in zip(problems.src, problems.dst)]
        scale, R, t, success, drawn = zip(*fits)
        return Fits(
            np.array(scale), np.stack(R), np.stack(t), np.array(success), float(np.mean(drawn))
        )

    return fit


def _open3d_fitter(problems: Problems) -> Callable[[], Fits]:
    import open3d
    from open3d.pipelines import registration

    open3d.utility.random.seed(0)
    n = problems.src.shape[1]
    correspondences = open3d.utility.Vector2iVector(
        np.repeat(np.arange(n, dtype=np.int32)[:, None], 2, 1)
    )
    estimation = registration.TransformationEstimationPointToPoint(with_scaling=True)
    criteria = registration.RANSACConvergenceCriteria(MAX_ITERATIONS, CONFIDENCE)
    centred = problems.src - problems.src.mean(1, keepdims=True)
    diameters = 2.0 * np.sqrt((centred**2).sum(-1).max(-1))
    distances = THRESHOLD * diameters * problems.scale

    def fit() -> Fits:
        scales, rotations, translations = [], [], []
        for src, dst, distance in zip(problems.src, problems.dst, distances):
            result = registration.registration_ransac_based_on_correspondence(
                open3d.geometry.PointCloud(open3d.utility.Vector3dVector(src)),
                open3d.geometry.PointCloud(open3d.utility.Vector3dVector(dst)),
                correspondences,
                float(distance),
                estimation,
                SAMPLE_SIZE,
                [],
                criteria,
            )
            transform = np.asarray(result.transformation)
            scale = float(np.cbrt(np.linalg.det(transform[:3, :3])))
            scales.append(scale)
            rotations.append(transform[:3, :3] / scale)
            translations.append(transform[:3, 3])
        scales = np.array(scales)
        return Fits(scales, np.stack(rotations), np.stack(translations), scales > 0, math.nan)

    return fit


def _posenet_fitter(problems: Problems, device: torch.device) -> Callable[[], Fits]:
    src = torch.from_numpy(problems.src).to(device=device, dtype=torch.float32)
    dst = torch.from_numpy(problems.dst).to(device=device, dtype=torch.float32)

    def fit() -> Fits:
        result = ransac_umeyama(
            src,
            dst,
            threshold=THRESHOLD,
            confidence=CONFIDENCE,
            max_iterations=MAX_ITERATIONS,
            min_inlier_ratio=MIN_INLIER_RATIO,
            seed=0,
        )
        return Fits(
            result.scale.double().cpu().numpy(),
            result.R.double().cpu().numpy(),
            result.t.double().cpu().numpy(),
            result.success.cpu().numpy(),
            float(result.iterations.double().mean()),
        )

    return fit


def _errors(fits: Fits, problems: Problems) -> tuple[float, float, float, float]:
    """Median rotation (deg), translation (mm) and scale (%) errors, and the success rate (%)."""
    rotation = rotation_error(torch.from_numpy(fits.R), torch.from_numpy(problems.R)).numpy()
    translation = np.linalg.norm(np.nan_to_num(fits.t, nan=np.inf) - problems.t, axis=-1)
    scale = np.abs(np.nan_to_num(fits.scale, nan=np.inf) - problems.scale) / problems.scale
    return (
        float(np.degrees(np.median(rotation))),
        1000.0 * float(np.median(translation)),
        100.0 * float(np.median(scale)),
        100.0 * float(np.mean(fits.success)),
    )


def comparison_rows(args: argparse.Namespace) -> list[list]:
    """One row per (objects, implementation, device): time per object, errors, speedup."""
    rows = []
    for objects in args.objects:
        problems = make_problems(objects, args.points, args.outliers, seed=objects)
        fitters = [("numpy", "cpu", _numpy_fitter(problems))]
        fitters += [
            ("posenet", str(d), _posenet_fitter(problems, d)) for d in torch_devices(args.devices)
        ]
        fitters.append(("open3d", "cpu", _open3d_fitter(problems)))
        reference = None
        for name, device, fit in fitters:
            fits = fit()
            per_object_ms = milliseconds_per_item(fit, objects, args.repeats, device)
            reference = per_object_ms if name == "numpy" else reference
            rotation, translation, scale, success = _errors(fits, problems)
            rows.append(
                [
                    objects,
                    name,
                    device,
                    per_object_ms,
                    reference / per_object_ms,
                    "-" if math.isnan(fits.hypotheses) else fits.hypotheses,
                    rotation,
                    translation,
                    scale,
                    success,
                ]
            )
        # The floor the noise allows: Umeyama on exactly the true inliers (no timing).
        floor = [
            _numpy_umeyama(s[~o], d[~o])
            for s, d, o in zip(problems.src, problems.dst, problems.outliers)
        ]
        scale, R, t = (np.array(v) for v in zip(*floor))
        fits = Fits(scale, R, t, np.ones(objects, dtype=bool), math.nan)
        rows.append(
            [objects, "umeyama on the true inliers", "cpu", "-", "-", "-", *_errors(fits, problems)]
        )
    return rows


def scaling_rows(args: argparse.Namespace) -> list[list]:
    """Time per object (ms) against points and objects: numpy, and posenet on each device."""
    rows = []
    for points in args.scaling_points:
        problems = make_problems(max(args.scaling_objects), points, args.outliers, seed=points)
        # numpy's time per object does not depend on the batch; a few objects give it.
        reference = problems.first(NUMPY_SCALING_OBJECTS)
        numpy_ms = milliseconds_per_item(_numpy_fitter(reference), len(reference.src), args.repeats)
        row = [points, numpy_ms]
        for device in torch_devices(args.devices):
            for objects in args.scaling_objects:
                fit = _posenet_fitter(problems.first(objects), device)
                row.append(milliseconds_per_item(fit, objects, args.repeats, device))
        rows.append(row)
    return rows


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", type=int, nargs="+", default=[1, 16, 64])
    parser.add_argument("--points", type=int, default=2000, help="correspondences per object")
    parser.add_argument("--outliers", type=float, default=0.3, help="share of gross outliers")
    parser.add_argument("--scaling-points", type=int, nargs="+", default=[500, 2000, 8000])
    parser.add_argument("--scaling-objects", type=int, nargs="+", default=[1, 16, 64])
    add_run_options(parser)
    args = parser.parse_args(argv)
    settings = {
        **vars(args),
        **use_threads(args.threads),
        "posenet_dtype": "float32",
        "noise_m": NOISE,
        "outlier_box_m": OUTLIER_BOX,
    }
    with torch.inference_mode():
        rows = comparison_rows(args)
    write_report(
        "fitting",
        [
            "objects",
            "implementation",
            "device",
            "ms/object",
            "speedup vs numpy",
            "hypotheses/object",
            "rotation err deg",
            "translation err mm",
            "scale err %",
            "success %",
        ],
        rows,
        settings=settings,
        target="posenet >= 10x faster than numpy for 64 objects on 2 CPU cores, "
        "equal or better accuracy",
    )
    with torch.inference_mode():
        rows = scaling_rows(args)
    columns = ["points", "numpy ms/object"]
    columns += [
        f"posenet {d} ms/object, {o} objects"
        for d in torch_devices(args.devices)
        for o in args.scaling_objects
    ]
    write_report(
        "fitting_scaling", columns, rows, settings={**settings, "load_average": os.getloadavg()}
    )


if __name__ == "__main__":
    main()
