"""BOP's pose errors (MSSD, MSPD, VSD), their recall over the BOP threshold ranges, and the BOP
results file.

The definitions follow the BOP toolkit (Hodan et al., "BOP Challenge 2020"):

- MSSD: ``min_S max_x || P_e x - P_g S x ||`` over the symmetry transforms ``S``, metres;
  correct below 0.05 .. 0.50 x the object diameter.
- MSPD: the same with the points projected into the image, pixels, scaled by
  ``640 / image_width`` so that the thresholds 5 .. 50 px mean the same at every resolution.
- VSD: the visible-surface discrepancy of depth renderings of the model in the two poses, for
  misalignment tolerances tau 0.05 .. 0.5 x diameter and visibility tolerance delta 15 mm; an
  estimate is correct when the error is below theta 0.05 .. 0.5.
- AR: the mean recall over each error's thresholds; BOP's AR is the mean of AR_VSD, AR_MSSD and
  AR_MSPD.

MSSD and MSPD evaluated as the toolkit does: pass the :class:`~posenet.assets.model.ObjectModel`
as ``points`` and its :class:`~posenet.geometry.symmetry.Symmetry` as ``symmetry_transforms``.
The maxima then run over the model's vertices (:func:`bop_model_points`; BOP loads the model's
PLY vertices), and a continuous symmetry is discretised as ``misc.get_symmetry_transformations``
does: ``ceil(pi / max_sym_disc_step)`` rotations per full turn, 315 at the toolkit's default
``max_sym_disc_step = 0.01`` (:func:`bop_continuous_steps`), each combined with the identity and
every discrete symmetry. Explicit point arrays (for example ``bop_model_points(model,
"sampled")``, surface samples) and explicit transform arrays are used as given.

Convention:
    Metres inside posenet. The results file stores translations in millimetres, as BOP's format
    requires; :func:`write_bop_results` and :func:`read_bop_results` convert at that boundary.
    A failed fit has a non-finite estimate; its MSSD and MSPD are ``inf`` (a miss). A ground
    truth without any estimate enters the recalls as an ``inf`` error.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from posenet.assets.model import ObjectModel
from posenet.atomic_io import write_atomic
from posenet.geometry.checks import RESULTS_ROTATION_TOLERANCE, as_tensor, is_rotation_matrix
from posenet.geometry.symmetry import Symmetry
from posenet.inference.estimate import PoseEstimate
from posenet.metrics.validation import check_finite, check_pose_arguments, check_shape

__all__ = [
    "BOP_MAX_SYM_DISC_STEP",
    "BOP_POINT_SOURCES",
    "BOP_RESULTS_HEADER",
    "MSPD_THRESHOLDS",
    "MSSD_THRESHOLDS",
    "VSD_DELTA",
    "VSD_TAUS",
    "VSD_THETAS",
    "BopRecall",
    "BopResult",
    "BopResultsError",
    "bop_average_recall",
    "bop_continuous_steps",
    "bop_model_points",
    "bop_symmetry_transforms",
    "mspd",
    "mspd_recall",
    "mssd",
    "mssd_recall",
    "read_bop_results",
    "recall_curve",
    "vsd",
    "vsd_recall",
    "write_bop_results",
]

_STEPS = np.arange(1, 11)
MSSD_THRESHOLDS: tuple[float, ...] = tuple(float(v) for v in 0.05 * _STEPS)
"""Correctness thresholds of MSSD as fractions of the object diameter: 0.05, 0.10, .., 0.50."""
MSPD_THRESHOLDS: tuple[float, ...] = tuple(float(v) for v in 5.0 * _STEPS)
"""Correctness thresholds of MSPD in pixels at 640 px image width: 5, 10, .., 50."""
VSD_TAUS: tuple[float, ...] = tuple(float(v) for v in 0.05 * _STEPS)
"""Misalignment tolerances of VSD as fractions of the object diameter: 0.05, .., 0.5."""
VSD_THETAS: tuple[float, ...] = tuple(float(v) for v in 0.05 * _STEPS)
"""Correctness thresholds of the VSD error: 0.05, .., 0.5."""
VSD_DELTA = 0.015
"""Visibility tolerance of VSD, metres (15 mm)."""
BOP_MAX_SYM_DISC_STEP = 0.01
"""The BOP toolkit's ``max_sym_disc_step``: the largest arc, as a fraction of the object diameter,
that a model point travels between consecutive rotations of a discretised continuous symmetry."""
_REFERENCE_WIDTH = 640.0
BOP_POINT_SOURCES = ("vertices", "sampled")
"""The point sets of :func:`bop_model_points`: the mesh's vertices (BOP) or surface samples."""
# Bound on the number of point-pair differences held at once over the symmetry transforms.
_MAX_ELEMENTS = 2**23


def bop_continuous_steps(max_sym_disc_step: float = BOP_MAX_SYM_DISC_STEP) -> int:
    """Number of rotations per full turn of a continuous symmetry, by the BOP toolkit's rule.

    The toolkit bounds the arc that the model point farthest from the axis travels between two
    consecutive rotations by ``max_sym_disc_step`` times the diameter. That point lies at most
    half a diameter from the axis, so a full turn is at most ``pi * diameter`` long and
    ``ceil(pi / max_sym_disc_step)`` equal steps suffice: the diameter (and the axis offset)
    cancel, and the count depends on the step alone.

    Args:
        max_sym_disc_step: the largest step as a fraction of the object diameter, in (0, inf).

    Returns:
        ``ceil(pi / max_sym_disc_step)``: 315 for the default 0.01, 63 for 0.05, 32 for 0.1.

    Example:
        >>> bop_continuous_steps()
        315
    """
    if (
        isinstance(max_sym_disc_step, bool)
        or not isinstance(max_sym_disc_step, int | float | np.integer | np.floating)
        or not math.isfinite(max_sym_disc_step)
        or max_sym_disc_step <= 0
    ):
        raise ValueError(
            "max_sym_disc_step: expected a positive finite fraction of the diameter, "
            f"got {max_sym_disc_step!r}"
        )
    return int(np.ceil(np.pi / float(max_sym_disc_step)))


def bop_symmetry_transforms(
    symmetry: Symmetry, max_sym_disc_step: float = BOP_MAX_SYM_DISC_STEP
) -> np.ndarray:
    """The symmetry transforms the BOP toolkit evaluates MSSD and MSPD with.

    The identity and the discrete transforms, each followed by every one of the
    :func:`bop_continuous_steps` rotations about the continuous axis when there is one (as
    ``misc.get_symmetry_transformations``).

    Args:
        symmetry: the object's symmetry.
        max_sym_disc_step: the toolkit's discretisation step, a fraction of the diameter.

    Returns:
        rigid transforms in metres, identity first, shape (M, 4, 4): ``M = 1 + K`` without a
        continuous axis, ``(1 + K) * ceil(pi / max_sym_disc_step)`` with one (``K`` discrete
        transforms).
    """
    if not isinstance(symmetry, Symmetry):
        raise ValueError(f"symmetry: expected a Symmetry, got {type(symmetry).__name__}")
    return symmetry.transforms(bop_continuous_steps(max_sym_disc_step))


def bop_model_points(
    model: ObjectModel, source: str = "vertices", count: int = 1000, seed: int = 0
) -> np.ndarray:
    """The model points MSSD and MSPD take their maxima over.

    Args:
        model: the object model.
        source: ``"vertices"`` (the mesh's vertices, as the BOP toolkit) or ``"sampled"``
            (``count`` points sampled uniformly on the surface with ``seed``; they miss the
            extreme vertices, so the errors come out lower than BOP's).
        count: number of sampled points (``"sampled"`` only).
        seed: seed of the sampling (``"sampled"`` only).

    Returns:
        object-frame points, metres, float64, shape (N, 3).
    """
    if not isinstance(model, ObjectModel):
        raise ValueError(f"model: expected an ObjectModel, got {type(model).__name__}")
    if source not in BOP_POINT_SOURCES:
        raise ValueError(f"source: expected one of {list(BOP_POINT_SOURCES)}, got {source!r}")
    if source == "sampled":
        return model.sample_points(count, seed=seed)
    return np.array(model.mesh.vertices, dtype=np.float64)


def _project(points: Tensor, K: Tensor) -> Tensor:
    """Pinhole projection of camera-frame points (..., N, 3) with K (..., 3, 3) to (..., N, 2)."""
    uvw = points @ K.transpose(-1, -2)
    return uvw[..., :2] / uvw[..., 2:]


def _symmetric_max_distance(
    R_est: Tensor,
    t_est: Tensor,
    R_gt: Tensor,
    t_gt: Tensor,
    points: Tensor | np.ndarray | ObjectModel,
    symmetry_transforms: Tensor | np.ndarray | Symmetry,
    K: Tensor | None,
    max_sym_disc_step: float | None,
) -> Tensor:
    """``min_S max_x || f(P_e x) - f(P_g S x) ||`` with f the identity or the projection by K."""
    like = R_gt if isinstance(R_gt, Tensor) else None
    if isinstance(points, ObjectModel):
        points = bop_model_points(points)
    if isinstance(points, np.ndarray):
        points = as_tensor(points, "points", like=like)
    if isinstance(symmetry_transforms, Symmetry):
        step = BOP_MAX_SYM_DISC_STEP if max_sym_disc_step is None else max_sym_disc_step
        symmetry_transforms = bop_symmetry_transforms(symmetry_transforms, step)
    elif max_sym_disc_step is not None:
        raise ValueError(
            "max_sym_disc_step: applies only when symmetry_transforms is a Symmetry, got "
            f"explicit transforms of type {type(symmetry_transforms).__name__}"
        )
    finite, R_safe, t_safe = check_pose_arguments(R_est, t_est, R_gt, t_gt, points)
    transforms = as_tensor(symmetry_transforms, "symmetry_transforms", like=R_gt)
    check_shape(transforms, "symmetry_transforms", (4, 4))
    if transforms.dim() < 3 or transforms.shape[-3] < 1:
        raise ValueError(
            "symmetry_transforms: expected shape (..., M, 4, 4) with M >= 1 "
            f"(Symmetry.transforms()), got {tuple(transforms.shape)}"
        )
    check_finite(transforms, "symmetry_transforms")
    eye = torch.eye(4, dtype=transforms.dtype, device=transforms.device)
    has_identity = ((transforms - eye).abs().amax((-1, -2)) < 1e-9).any(-1)
    if not bool(has_identity.all()):
        # Without the identity a perfect estimate would not score zero.
        raise ValueError("symmetry_transforms: expected the identity among the transforms")

    est = points @ R_safe.transpose(-1, -2) + t_safe.unsqueeze(-2)  # (..., N, 3)
    R_sym = R_gt.unsqueeze(-3) @ transforms[..., :3, :3]  # (..., M, 3, 3)
    t_sym = (R_gt.unsqueeze(-3) @ transforms[..., :3, 3:]).squeeze(-1) + t_gt.unsqueeze(-2)
    if K is not None:
        K = as_tensor(K, "K", like=R_gt)
        check_shape(K, "K", (3, 3))
        check_finite(K, "K")
        behind = est[..., 2].amin(-1) <= 0
        finite = finite & ~behind
        est = _project(est, K)
    batch = torch.broadcast_shapes(est.shape[:-2], R_sym.shape[:-3])
    count = transforms.shape[-3]
    per_transform = max(1, math.prod(batch) * points.shape[-2] * 3)
    chunk = max(1, _MAX_ELEMENTS // per_transform)
    best = []
    for start in range(0, count, chunk):
        gt = points.unsqueeze(-3) @ R_sym[..., start : start + chunk, :, :].transpose(-1, -2)
        gt = gt + t_sym[..., start : start + chunk, None, :]  # (..., m, N, 3)
        if K is not None:
            if bool((gt[..., 2] <= 0).any()):
                raise ValueError("t_gt: the ground-truth pose puts model points behind the camera")
            gt = _project(gt, K.unsqueeze(-3))
        distance = torch.linalg.vector_norm(est.unsqueeze(-3) - gt, dim=-1).amax(-1)
        best.append(distance)
    error = torch.cat(best, dim=-1).amin(-1)
    error, finite = torch.broadcast_tensors(error, finite)
    return torch.where(finite, error, torch.full_like(error, math.inf))


def mssd(
    R_est: Tensor,
    t_est: Tensor,
    R_gt: Tensor,
    t_gt: Tensor,
    points: Tensor | np.ndarray | ObjectModel,
    symmetry_transforms: Tensor | np.ndarray | Symmetry,
    *,
    max_sym_disc_step: float | None = None,
) -> Tensor:
    """Maximum symmetry-aware surface distance (BOP's MSSD), metres.

    Args:
        R_est: estimated rotations, shape (..., 3, 3).
        t_est: estimated translations, metres, shape (..., 3).
        R_gt: ground-truth rotations, shape (..., 3, 3).
        t_gt: ground-truth translations, metres, shape (..., 3).
        points: model points, object frame, metres, shape (..., N, 3) (a numpy array takes
            R_gt's dtype); or the ObjectModel, whose vertices are used (as BOP:
            :func:`bop_model_points`).
        symmetry_transforms: the object's symmetry transforms including the identity, metres,
            shape (M, 4, 4) or (..., M, 4, 4), as ``Symmetry.transforms()`` gives them; or the
            Symmetry, discretised by BOP's rule (:func:`bop_symmetry_transforms`).
        max_sym_disc_step: BOP's discretisation step for a Symmetry (None: 0.01); an error
            with explicit transforms.

    Returns:
        the error in metres, shape (...); ``inf`` where the estimate is not finite.
    """
    return _symmetric_max_distance(
        R_est, t_est, R_gt, t_gt, points, symmetry_transforms, None, max_sym_disc_step
    )


def mspd(
    R_est: Tensor,
    t_est: Tensor,
    R_gt: Tensor,
    t_gt: Tensor,
    points: Tensor | np.ndarray | ObjectModel,
    symmetry_transforms: Tensor | np.ndarray | Symmetry,
    K: Tensor | np.ndarray,
    image_width: int,
    *,
    max_sym_disc_step: float | None = None,
) -> Tensor:
    """Maximum symmetry-aware projection distance (BOP's MSPD), in pixels at 640 px width.

    The distance in pixels is multiplied by ``640 / image_width``, so that the same scene imaged
    at another resolution (with the intrinsics scaled accordingly) has the same error.

    Args:
        R_est: estimated rotations, shape (..., 3, 3).
        t_est: estimated translations, metres, shape (..., 3).
        R_gt: ground-truth rotations, shape (..., 3, 3).
        t_gt: ground-truth translations, metres, shape (..., 3).
        points: model points, object frame, metres, shape (..., N, 3) (a tensor or numpy
            array); or the ObjectModel, whose vertices are used (as BOP).
        symmetry_transforms: symmetry transforms including the identity, shape (..., M, 4, 4);
            or the Symmetry, discretised by BOP's rule (:func:`bop_symmetry_transforms`).
        K: pinhole intrinsics (OpenCV convention), shape (..., 3, 3).
        image_width: width of the image the intrinsics belong to, pixels.
        max_sym_disc_step: BOP's discretisation step for a Symmetry (None: 0.01); an error
            with explicit transforms.

    Returns:
        the error in pixels scaled to 640 px width, shape (...); ``inf`` where the estimate is
        not finite or puts a model point at or behind the camera plane.

    Raises:
        ValueError: bad shapes, a ground truth that puts points behind the camera, a
            non-positive ``image_width``.
    """
    if isinstance(image_width, bool) or not isinstance(image_width, int | np.integer):
        raise ValueError(f"image_width: expected an integer number of pixels, got {image_width!r}")
    if image_width <= 0:
        raise ValueError(f"image_width: expected a positive number of pixels, got {image_width}")
    error = _symmetric_max_distance(
        R_est, t_est, R_gt, t_gt, points, symmetry_transforms, K, max_sym_disc_step
    )
    return error * (_REFERENCE_WIDTH / float(image_width))


def _distance_image(depth: Tensor, K: Tensor) -> Tensor:
    """Distance from the optical centre of each pixel's 3D point, from a depth map (..., H, W)."""
    height, width = depth.shape[-2:]
    u = torch.arange(width, dtype=depth.dtype, device=depth.device)
    v = torch.arange(height, dtype=depth.dtype, device=depth.device)
    x = (u - K[..., 0, 2, None]) / K[..., 0, 0, None]  # (..., W)
    y = (v - K[..., 1, 2, None]) / K[..., 1, 1, None]  # (..., H)
    scale = torch.sqrt(x.unsqueeze(-2) ** 2 + y.unsqueeze(-1) ** 2 + 1.0)
    return depth * scale


def vsd(
    depth_est: Tensor | np.ndarray,
    depth_gt: Tensor | np.ndarray,
    depth_test: Tensor | np.ndarray,
    K: Tensor | np.ndarray,
    diameter: float,
    taus: Iterable[float] = VSD_TAUS,
    delta: float = VSD_DELTA,
    visibility: str = "bop19",
) -> Tensor:
    """Visible surface discrepancy (BOP's VSD) from depth maps rendered by the caller.

    Depths become distances from the optical centre; the visible parts of the model in the two
    poses are the pixels where the rendering is not more than ``delta`` behind the test depth
    (``"bop19"`` also counts pixels without a test measurement as visible, ``"bop18"`` does not;
    the estimate is also visible wherever the ground truth is visible and the estimate has
    depth). With ``V_e`` and ``V_g`` the two visibility masks, the error for a tolerance tau is
    ``1 - |{p in V_e & V_g : |d_e(p) - d_g(p)| < tau * diameter}| / |V_e | V_g|``, and 1 when the
    union is empty.

    Args:
        depth_est: depth of the model alone in the estimated pose, metres, 0 where the model is
            absent, shape (..., H, W).
        depth_gt: the same in the ground-truth pose, shape (..., H, W).
        depth_test: the observed depth of the test image, metres, 0 where there is no
            measurement, shape (..., H, W).
        K: pinhole intrinsics of the three maps (OpenCV convention), shape (..., 3, 3).
        diameter: the object diameter, metres (the taus are fractions of it, as BOP 2019+).
        taus: misalignment tolerances as fractions of the diameter.
        delta: visibility tolerance, metres.
        visibility: ``"bop19"`` (the BOP 2019+ definition) or ``"bop18"``.

    Returns:
        the VSD error in [0, 1] per tau, shape (..., len(taus)).
    """
    if visibility not in ("bop18", "bop19"):
        raise ValueError(f"visibility: expected one of ['bop18', 'bop19'], got {visibility!r}")
    depth_test = as_tensor(depth_test, "depth_test")
    if not torch.is_floating_point(depth_test):
        depth_test = depth_test.double()
    depth_est = as_tensor(depth_est, "depth_est", like=depth_test)
    depth_gt = as_tensor(depth_gt, "depth_gt", like=depth_test)
    K = as_tensor(K, "K", like=depth_test)
    check_shape(K, "K", (3, 3))
    for x, name in ((depth_est, "depth_est"), (depth_gt, "depth_gt"), (depth_test, "depth_test")):
        if x.dim() < 2:
            raise ValueError(f"{name}: expected shape (..., H, W), got {tuple(x.shape)}")
        check_finite(x, name)
        if bool((x < 0).any()):
            raise ValueError(f"{name}: expected non-negative depths, got negative values")
    if not depth_est.shape[-2:] == depth_gt.shape[-2:] == depth_test.shape[-2:]:
        raise ValueError(
            "depth_est, depth_gt, depth_test: expected the same image size, got "
            f"{tuple(depth_est.shape)}, {tuple(depth_gt.shape)} and {tuple(depth_test.shape)}"
        )
    if not math.isfinite(diameter) or diameter <= 0:
        raise ValueError(f"diameter: expected a positive length in metres, got {diameter}")
    if not math.isfinite(delta) or delta < 0:
        raise ValueError(f"delta: expected a non-negative length in metres, got {delta}")
    tau = torch.as_tensor(list(taus), dtype=depth_test.dtype, device=depth_test.device)
    if tau.dim() != 1 or tau.numel() == 0 or not bool((tau > 0).all()):
        raise ValueError(f"taus: expected positive tolerances, got {tau.tolist()}")

    dist_test = _distance_image(depth_test, K)
    dist_gt = _distance_image(depth_gt, K)
    dist_est = _distance_image(depth_est, K)

    def visible(dist_model: Tensor) -> Tensor:
        in_front = dist_model - dist_test <= delta
        if visibility == "bop18":
            return in_front & (dist_model > 0) & (dist_test > 0)
        return (in_front | (dist_test == 0)) & (dist_model > 0)

    visible_gt = visible(dist_gt)
    visible_est = visible(dist_est) | (visible_gt & (dist_est > 0))
    both = visible_gt & visible_est
    union = (visible_gt | visible_est).flatten(-2).sum(-1)
    discrepancy = (dist_est - dist_gt).abs() / diameter
    matched = (discrepancy.unsqueeze(-1) < tau) & both.unsqueeze(-1)  # (..., H, W, T)
    matched_count = matched.flatten(-3, -2).sum(-2).to(depth_test.dtype)
    union = union.to(depth_test.dtype).unsqueeze(-1)
    error = 1.0 - matched_count / union.clamp_min(1.0)
    return torch.where(union > 0, error, torch.ones_like(error))


def recall_curve(errors: Tensor, thresholds: Tensor) -> Tensor:
    """Share of ground-truth targets whose error is below each threshold.

    Args:
        errors: one error per target, shape (N,) (``inf`` for a missing or failed estimate).
        thresholds: shape (T,), or (T, N) for per-target thresholds.

    Returns:
        the recall per threshold, shape (T,); NaN and inf errors are misses.
    """
    if errors.dim() != 1 or errors.numel() == 0:
        raise ValueError(f"errors: expected shape (N,) with N >= 1, got {tuple(errors.shape)}")
    thresholds = thresholds.to(errors)
    if thresholds.dim() == 1:
        thresholds = thresholds.unsqueeze(-1)
    if thresholds.dim() != 2 or thresholds.shape[-1] not in (1, errors.numel()):
        raise ValueError(
            f"thresholds: expected shape (T,) or (T, {errors.numel()}), "
            f"got {tuple(thresholds.shape)}"
        )
    return (errors < thresholds).to(errors.dtype).mean(-1)


def _diameters(diameters: Tensor | float, errors: Tensor) -> Tensor:
    diameters = torch.as_tensor(diameters, dtype=errors.dtype, device=errors.device)
    diameters = diameters.expand(errors.shape[:1])
    if not bool(torch.isfinite(diameters).all()) or not bool((diameters > 0).all()):
        raise ValueError("diameters: expected positive finite object diameters in metres")
    return diameters


def mssd_recall(
    errors: Tensor,
    diameters: Tensor | float,
    thresholds: Iterable[float] = MSSD_THRESHOLDS,
) -> Tensor:
    """MSSD recall at each threshold (fractions of the diameter), shape (T,).

    Args:
        errors: MSSD errors, metres, one per target, shape (N,).
        diameters: object diameter per target (or one for all), metres.
        thresholds: fractions of the diameter.
    """
    fractions = torch.as_tensor(list(thresholds), dtype=errors.dtype, device=errors.device)
    return recall_curve(errors, fractions[:, None] * _diameters(diameters, errors))


def mspd_recall(errors: Tensor, thresholds: Iterable[float] = MSPD_THRESHOLDS) -> Tensor:
    """MSPD recall at each threshold (pixels at 640 px width), shape (T,).

    Args:
        errors: MSPD errors as :func:`mspd` returns them, one per target, shape (N,).
        thresholds: pixels.
    """
    return recall_curve(errors, torch.as_tensor(list(thresholds), dtype=errors.dtype))


def vsd_recall(errors: Tensor, thetas: Iterable[float] = VSD_THETAS) -> Tensor:
    """VSD recall for each tau and correctness threshold theta.

    Args:
        errors: VSD errors, one row per target and one column per tau, shape (N, T_tau).
        thetas: correctness thresholds on the error.

    Returns:
        the recall, shape (T_tau, T_theta).
    """
    if errors.dim() != 2 or errors.shape[0] == 0:
        raise ValueError(
            f"errors: expected shape (N, T_tau) with N >= 1, got {tuple(errors.shape)}"
        )
    theta = torch.as_tensor(list(thetas), dtype=errors.dtype, device=errors.device)
    return torch.stack([recall_curve(column, theta) for column in errors.unbind(-1)])


@dataclass(frozen=True)
class BopRecall:
    """BOP's average recalls and the recall curves they average.

    Attributes:
        ar_mssd: mean MSSD recall over its thresholds.
        ar_mspd: mean MSPD recall over its thresholds.
        ar_vsd: mean VSD recall over taus and thetas, or None when no VSD errors were given.
        ar: mean of the average recalls that were computed (BOP's AR when VSD is included).
        mssd_recall: recall per MSSD threshold, shape (10,).
        mspd_recall: recall per MSPD threshold, shape (10,).
        vsd_recall: recall per tau and theta, shape (10, 10), or None.
    """

    ar_mssd: float
    ar_mspd: float
    ar_vsd: float | None
    ar: float
    mssd_recall: np.ndarray
    mspd_recall: np.ndarray
    vsd_recall: np.ndarray | None


def bop_average_recall(
    mssd_errors: Tensor,
    mspd_errors: Tensor,
    diameters: Tensor | float,
    vsd_errors: Tensor | None = None,
) -> BopRecall:
    """BOP's AR_MSSD, AR_MSPD, AR_VSD and their mean, from one error per ground-truth target.

    Args:
        mssd_errors: MSSD per target, metres, shape (N,); ``inf`` for a missed target.
        mspd_errors: MSPD per target, pixels at 640 px width, shape (N,).
        diameters: object diameter per target, metres, shape (N,) or a number.
        vsd_errors: VSD per target and tau (:data:`VSD_TAUS`), shape (N, 10); ``1`` for a
            missed target. None leaves VSD out of ``ar``.

    Returns:
        the recalls; a ground truth fed in as the estimate scores 1.0 on every one.
    """
    if mssd_errors.shape != mspd_errors.shape:
        raise ValueError(
            "mssd_errors, mspd_errors: expected one error per target each, got shapes "
            f"{tuple(mssd_errors.shape)} and {tuple(mspd_errors.shape)}"
        )
    mssd_curve = mssd_recall(mssd_errors, diameters)
    mspd_curve = mspd_recall(mspd_errors)
    averages = [float(mssd_curve.mean()), float(mspd_curve.mean())]
    vsd_curve = None
    if vsd_errors is not None:
        if vsd_errors.shape != (mssd_errors.shape[0], len(VSD_TAUS)):
            raise ValueError(
                f"vsd_errors: expected shape ({mssd_errors.shape[0]}, {len(VSD_TAUS)}), "
                f"got {tuple(vsd_errors.shape)}"
            )
        vsd_curve = vsd_recall(vsd_errors)
        averages.insert(0, float(vsd_curve.mean()))
    return BopRecall(
        ar_mssd=averages[-2],
        ar_mspd=averages[-1],
        ar_vsd=averages[0] if vsd_curve is not None else None,
        ar=float(np.mean(averages)),
        mssd_recall=mssd_curve.cpu().numpy(),
        mspd_recall=mspd_curve.cpu().numpy(),
        vsd_recall=None if vsd_curve is None else vsd_curve.cpu().numpy(),
    )


# ---------------------------------------------------------------------------------- results file

BOP_RESULTS_HEADER = "scene_id,im_id,obj_id,score,R,t,time"
_MM = 1000.0


class BopResultsError(ValueError):
    """A BOP results file is missing or malformed; the message names the file and line."""


@dataclass(frozen=True, eq=False)
class BopResult:
    """One pose estimate of a BOP results file.

    Attributes:
        scene_id: BOP scene id.
        im_id: image id within the scene.
        obj_id: object id (positive).
        score: confidence of the estimate.
        R: rotation, shape (3, 3).
        t: translation, metres, shape (3,) (millimetres in the file).
        time: seconds spent on the image, the same for every estimate of an image; -1 if
            unknown (BOP's convention).
    """

    scene_id: int
    im_id: int
    obj_id: int
    score: float
    R: np.ndarray
    t: np.ndarray
    time: float = -1.0

    def __post_init__(self) -> None:
        for name in ("scene_id", "im_id", "obj_id"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
                raise ValueError(f"{name}: expected a non-negative integer, got {value!r}")
        if self.obj_id < 1:
            raise ValueError(f"obj_id: expected a positive integer, got {self.obj_id}")
        R = np.asarray(self.R, dtype=np.float64)
        t = np.asarray(self.t, dtype=np.float64).reshape(-1)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)):
            raise ValueError(f"R: expected a finite 3x3 rotation, got shape {R.shape}")
        if not is_rotation_matrix(R, RESULTS_ROTATION_TOLERANCE):
            raise ValueError("R: expected a rotation matrix (orthonormal, determinant +1)")
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise ValueError(f"t: expected 3 finite numbers (metres), got {self.t!r}")
        for name in ("score", "time"):
            if not math.isfinite(float(getattr(self, name))):
                raise ValueError(f"{name}: expected a finite number, got {getattr(self, name)!r}")
        object.__setattr__(self, "scene_id", int(self.scene_id))
        object.__setattr__(self, "im_id", int(self.im_id))
        object.__setattr__(self, "obj_id", int(self.obj_id))
        object.__setattr__(self, "score", float(self.score))
        object.__setattr__(self, "time", float(self.time))
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", t)

    @classmethod
    def from_estimate(cls, estimate: PoseEstimate, scene_id: int, im_id: int) -> BopResult:
        """The row of a successful instance-level estimate (``key`` = obj_id) of image
        ``(scene_id, im_id)``; a failed one has no row (BOP counts its target as a miss)."""
        if not estimate.success:
            raise ValueError("estimate: a failed estimate has no BOP row; leave it out")
        if estimate.key is None:
            raise ValueError("estimate: expected an instance-level estimate with an obj_id (key)")
        return cls(
            scene_id=scene_id,
            im_id=im_id,
            obj_id=estimate.key,
            score=estimate.score,
            R=estimate.R,
            t=estimate.t,
            time=estimate.image_time,
        )

    def to_estimate(self, image_id: str) -> PoseEstimate:
        """The row as an estimate of image ``image_id`` (no box size: a row has none)."""
        return PoseEstimate(R=self.R, t=self.t, scale=1.0, success=True, score=self.score).claim(
            image_id, self.obj_id, self.time
        )


def _numbers(values: Iterable[float]) -> str:
    # repr is the shortest text that reads back to the same float.
    return " ".join(repr(float(v)) for v in values)


def write_bop_results(path: str | os.PathLike, rows: Iterable[BopResult]) -> Path:
    """Write estimates as a BOP results CSV (``scene_id,im_id,obj_id,score,R,t,time``).

    ``R`` is written row-wise as 9 space-separated numbers and ``t`` in millimetres; the file is
    written atomically. Failed fits cannot be represented: leave them out (the BOP toolkit then
    counts their targets as misses).

    Args:
        path: destination file.
        rows: the estimates.

    Returns:
        the path written.
    """
    lines = [BOP_RESULTS_HEADER]
    for k, row in enumerate(rows):
        if not isinstance(row, BopResult):
            raise ValueError(f"rows[{k}]: expected a BopResult, got {type(row).__name__}")
        lines.append(
            f"{row.scene_id},{row.im_id},{row.obj_id},{row.score!r},{_numbers(row.R.reshape(-1))},"
            f"{_numbers(row.t * _MM)},{row.time!r}"
        )
    return write_atomic(path, "\n".join(lines) + "\n")


def read_bop_results(path: str | os.PathLike) -> list[BopResult]:
    """Read a BOP results CSV written by :func:`write_bop_results` or any BOP method.

    Args:
        path: the CSV file.

    Returns:
        the estimates, translations converted to metres.

    Raises:
        BopResultsError: the file is missing, the header is not BOP's, or a line is malformed
            (the message names the file and the line number).
    """
    path = Path(path)
    if not path.is_file():
        raise BopResultsError(f"path: no BOP results file at {path}")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise BopResultsError(f"path: cannot read {path}: {error}") from error
    lines = text.splitlines()
    if not lines or lines[0].strip() != BOP_RESULTS_HEADER:
        found = lines[0].strip() if lines else "an empty file"
        raise BopResultsError(
            f"{path}:1: expected the header {BOP_RESULTS_HEADER!r}, got {found!r}"
        )
    rows = []
    for number, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        fields = line.split(",")
        if len(fields) != 7:
            raise BopResultsError(
                f"{path}:{number}: expected 7 comma-separated fields, got {len(fields)}"
            )
        try:
            R = np.array(fields[4].split(), dtype=np.float64)
            t = np.array(fields[5].split(), dtype=np.float64)
            if R.size != 9:
                raise ValueError(f"R: expected 9 numbers, got {R.size}")
            if t.size != 3:
                raise ValueError(f"t: expected 3 numbers, got {t.size}")
            rows.append(
                BopResult(
                    scene_id=int(fields[0]),
                    im_id=int(fields[1]),
                    obj_id=int(fields[2]),
                    score=float(fields[3]),
                    R=R.reshape(3, 3),
                    t=t / _MM,
                    time=float(fields[6]),
                )
            )
        except ValueError as error:
            raise BopResultsError(f"{path}:{number}: {error}") from error
    return rows
