"""Training losses: rotation (chordal, geodesic, point matching) and dense coordinate losses.

Every rotation loss is symmetry aware in the same way: when symmetries are given, the ground
truth is first replaced by its symmetric equivalent closest to the estimate
(:func:`posenet.geometry.symmetry.closest_symmetric_rotation`), so an estimate that differs from
the ground truth by a symmetry of the object costs nothing. Dense losses take a stack of
candidate targets (the ground truth under each symmetry transform) and keep the cheapest, as NOCS
does for bottles, bowls and cans.

Convention:
    Rotations are (..., 3, 3) matrices acting on column vectors; symmetries act in the object
    frame (the equivalents of ``R`` are ``R @ S``). Dense maps are channel first: (B, 3, H, W).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from posenet.geometry.rotations import geodesic_distance
from posenet.geometry.symmetry import closest_symmetric_rotation

__all__ = [
    "ROTATION_LOSSES",
    "COORDINATE_LOSSES",
    "chordal_loss",
    "geodesic_loss",
    "point_matching_loss",
    "rotation_loss",
    "mask_loss",
    "symmetric_coordinate_targets",
    "coordinate_loss_candidates",
    "symmetric_coordinate_loss",
]

ROTATION_LOSSES = ("chordal", "geodesic", "point_matching")
COORDINATE_LOSSES = ("l1", "bins")


def _check_rotations(R_est: Tensor, R_gt: Tensor) -> None:
    if R_est.shape[-2:] != (3, 3) or R_gt.shape != R_est.shape:
        raise ValueError(
            f"R_est, R_gt: expected two tensors of the same shape (..., 3, 3), "
            f"got {tuple(R_est.shape)} and {tuple(R_gt.shape)}"
        )


def _symmetric_target(
    R_est: Tensor, R_gt: Tensor, axis: Tensor | None, rotations: Tensor | None
) -> Tensor:
    if axis is None and rotations is None:
        return R_gt
    # The choice of the equivalent is a minimum over symmetries: by the envelope theorem its
    # gradient is the gradient at the minimiser, so the choice itself needs no gradient.
    return closest_symmetric_rotation(R_est.detach(), R_gt, axis, rotations)


def chordal_loss(
    R_est: Tensor, R_gt: Tensor, axis: Tensor | None = None, rotations: Tensor | None = None
) -> Tensor:
    """Mean squared chordal distance ``||R_est - R_gt||_F^2`` (the matrix MSE times 9).

    Args:
        R_est: estimated rotations, shape (..., 3, 3).
        R_gt: ground-truth rotations, shape (..., 3, 3).
        axis: continuous symmetry axes, shape (..., 3) (zero rows for none), or None.
        rotations: discrete symmetry rotations with the identity, shape (..., K, 3, 3), or None.

    Returns:
        the loss, a scalar.
    """
    _check_rotations(R_est, R_gt)
    target = _symmetric_target(R_est, R_gt, axis, rotations)
    return ((R_est - target) ** 2).sum((-1, -2)).mean()


def geodesic_loss(
    R_est: Tensor, R_gt: Tensor, axis: Tensor | None = None, rotations: Tensor | None = None
) -> Tensor:
    """Mean geodesic angle between estimate and ground truth, radians.

    Uses :func:`posenet.geometry.rotations.geodesic_distance`, whose stable form keeps the value
    and the gradient finite near 0 and pi (acos would have an infinite slope at 0).

    Args:
        R_est: estimated rotations, shape (..., 3, 3).
        R_gt: ground-truth rotations, shape (..., 3, 3).
        axis: continuous symmetry axes, shape (..., 3), or None.
        rotations: discrete symmetry rotations, shape (..., K, 3, 3), or None.

    Returns:
        the loss, a scalar (radians).
    """
    _check_rotations(R_est, R_gt)
    target = _symmetric_target(R_est, R_gt, axis, rotations)
    return geodesic_distance(R_est, target).mean()


def point_matching_loss(
    R_est: Tensor,
    R_gt: Tensor,
    points: Tensor,
    axis: Tensor | None = None,
    rotations: Tensor | None = None,
) -> Tensor:
    """Mean L1 distance between model points rotated by the estimate and by the ground truth.

    The rotation-only point matching loss of GDR-Net: ``mean |R_est p - R_gt* p|_1 / 3`` over the
    points ``p`` of each object, ``R_gt*`` the closest symmetric equivalent of the ground truth.

    Args:
        R_est: estimated rotations, shape (B, 3, 3).
        R_gt: ground-truth rotations, shape (B, 3, 3).
        points: model points in the object frame, metres, shape (B, N, 3).
        axis: continuous symmetry axes, shape (B, 3), or None.
        rotations: discrete symmetry rotations, shape (B, K, 3, 3), or None.

    Returns:
        the loss, a scalar (metres).
    """
    _check_rotations(R_est, R_gt)
    if points.dim() != 3 or points.shape[-1] != 3 or points.shape[0] != R_est.shape[0]:
        raise ValueError(
            f"points: expected shape ({R_est.shape[0]}, N, 3), got {tuple(points.shape)}"
        )
    target = _symmetric_target(R_est, R_gt, axis, rotations)
    difference = points @ (R_est - target).transpose(-1, -2)
    return difference.abs().mean()


def rotation_loss(
    kind: str,
    R_est: Tensor,
    R_gt: Tensor,
    points: Tensor | None = None,
    axis: Tensor | None = None,
    rotations: Tensor | None = None,
) -> Tensor:
    """The rotation loss named ``kind`` (one of :data:`ROTATION_LOSSES`).

    Args:
        kind: "chordal", "geodesic" or "point_matching" (which needs ``points``).
        R_est: estimated rotations, shape (B, 3, 3).
        R_gt: ground-truth rotations, shape (B, 3, 3).
        points: model points, shape (B, N, 3), for "point_matching".
        axis: continuous symmetry axes, shape (B, 3), or None.
        rotations: discrete symmetry rotations, shape (B, K, 3, 3), or None.

    Returns:
        the loss, a scalar.
    """
    if kind == "chordal":
        return chordal_loss(R_est, R_gt, axis, rotations)
    if kind == "geodesic":
        return geodesic_loss(R_est, R_gt, axis, rotations)
    if kind == "point_matching":
        if points is None:
            raise ValueError("points: the point_matching loss needs model points, got None")
        return point_matching_loss(R_est, R_gt, points, axis, rotations)
    raise ValueError(
        f"loss: unknown rotation loss {kind!r}; expected one of {list(ROTATION_LOSSES)}"
    )


def mask_loss(logits: Tensor, mask: Tensor) -> Tensor:
    """Binary cross-entropy of mask logits (B, H, W) against a boolean mask (B, H, W)."""
    if logits.shape != mask.shape:
        raise ValueError(
            "logits, mask: expected the same shape, "
            f"got {tuple(logits.shape)} and {tuple(mask.shape)}"
        )
    return F.binary_cross_entropy_with_logits(logits, mask.to(logits.dtype))


def symmetric_coordinate_targets(coords: Tensor, transforms: Tensor) -> Tensor:
    """Object-coordinate maps of the ground truth under each symmetry transform.

    If the pose ``(R, t)`` is replaced by the equivalent ``(R S_R, R S_t + t)``, the surface
    point seen at a pixel has coordinates ``S^-1 p`` in the object frame; this returns them.

    Args:
        coords: object coordinates, metres, shape (B, 3, H, W).
        transforms: symmetry transforms (identity included), shape (B, M, 4, 4).

    Returns:
        coordinate maps, shape (B, M, 3, H, W).
    """
    if coords.dim() != 4 or coords.shape[1] != 3:
        raise ValueError(f"coords: expected shape (B, 3, H, W), got {tuple(coords.shape)}")
    if (
        transforms.dim() != 4
        or transforms.shape[-2:] != (4, 4)
        or transforms.shape[0] != coords.shape[0]
    ):
        raise ValueError(
            f"transforms: expected shape ({coords.shape[0]}, M, 4, 4), "
            f"got {tuple(transforms.shape)}"
        )
    transforms = transforms.to(coords)
    rotation = transforms[..., :3, :3]
    translation = transforms[..., :3, 3]
    centred = coords.unsqueeze(1) - translation[..., None, None]
    # S^-1 p = S_R^T (p - S_t), applied to every pixel.
    return torch.einsum("bmji,bmjhw->bmihw", rotation, centred)


def coordinate_loss_candidates(
    prediction: Tensor, targets: Tensor, mask: Tensor, kind: str = "l1"
) -> Tensor:
    """Per-sample loss of a predicted coordinate map against each candidate target.

    Args:
        prediction: for "l1" coordinates in [0, 1], shape (B, 3, H, W); for "bins" logits over
            equal bins of [0, 1] per axis, shape (B, 3, bins, H, W).
        targets: normalised candidate targets in [0, 1], shape (B, M, 3, H, W).
        mask: pixels that carry a label, shape (B, H, W) bool.
        kind: "l1" (mean absolute error) or "bins" (cross-entropy of the target's bin).

    Returns:
        the mean loss over labelled pixels of each sample and candidate, shape (B, M); samples
        without labelled pixels have loss 0.
    """
    if kind not in COORDINATE_LOSSES:
        raise ValueError(
            f"kind: unknown coordinate loss {kind!r}; expected one of {list(COORDINATE_LOSSES)}"
        )
    if (
        targets.dim() != 5
        or targets.shape[2] != 3
        or mask.shape != (targets.shape[0], *targets.shape[-2:])
    ):
        raise ValueError(
            f"targets, mask: expected shapes (B, M, 3, H, W) and (B, H, W), "
            f"got {tuple(targets.shape)} and {tuple(mask.shape)}"
        )
    weight = mask.to(targets.dtype)[:, None]  # (B, 1, H, W)
    count = weight.sum((-1, -2)).clamp(min=1.0)
    if kind == "l1":
        if prediction.shape != (targets.shape[0], 3, *targets.shape[-2:]):
            raise ValueError(
                f"prediction: expected shape {(targets.shape[0], 3, *targets.shape[-2:])}, "
                f"got {tuple(prediction.shape)}"
            )
        error = (prediction.unsqueeze(1) - targets).abs().mean(2)  # (B, M, H, W)
    else:
        if (
            prediction.dim() != 5
            or prediction.shape[1] != 3
            or prediction.shape[-2:] != targets.shape[-2:]
        ):
            raise ValueError(
                "prediction: expected bin logits of shape (B, 3, bins, H, W), "
                f"got {tuple(prediction.shape)}"
            )
        bins = prediction.shape[2]
        index = (targets * bins).floor().clamp(0, bins - 1).long()  # (B, M, 3, H, W)
        log_probability = F.log_softmax(prediction, dim=2)  # (B, 3, bins, H, W)
        # The M candidates are gathered along the bin dimension of the one log-softmax: gathering
        # from a view expanded over the candidates would make the backward pass fill and reduce a
        # gradient M times the size of the logits.
        picked = torch.gather(log_probability, 2, index.transpose(1, 2)).transpose(1, 2)
        error = -picked.mean(2)
    return (error * weight).sum((-1, -2)) / count


def symmetric_coordinate_loss(
    prediction: Tensor, targets: Tensor, mask: Tensor, kind: str = "l1"
) -> Tensor:
    """Coordinate loss against the cheapest candidate target per sample, averaged over samples.

    Args:
        prediction: see :func:`coordinate_loss_candidates`.
        targets: normalised candidate targets, shape (B, M, 3, H, W); M = 1 without symmetry.
        mask: labelled pixels, shape (B, H, W) bool.
        kind: "l1" or "bins".

    Returns:
        the loss, a scalar.
    """
    return coordinate_loss_candidates(prediction, targets, mask, kind).min(dim=1).values.mean()
