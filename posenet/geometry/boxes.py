"""Oriented 3D boxes: their corners and the exact intersection over union of two boxes.

A box is given by a pose ``[R t; 0 1]`` and full side lengths ``size = (sx, sy, sz)``: it is the
set ``{R p + t : |p_i| <= size_i / 2}``, centred at the pose origin and aligned with the pose
axes (for a NOCS prediction, the object frame).

Convention:
    Corner ``k`` of :func:`box_corners` (k = 0..7) has the sign pattern of the binary digits of
    ``k``, x first: bit 2 is x, bit 1 is y, bit 0 is z, and a digit 0 means the minus side::

        0 (-,-,-)  1 (-,-,+)  2 (-,+,-)  3 (-,+,+)  4 (+,-,-)  5 (+,-,+)  6 (+,+,-)  7 (+,+,+)

    (``itertools.product((-1, 1), repeat=3)``). Corners ``k`` and ``k ^ 4`` differ along x,
    ``k ^ 2`` along y and ``k ^ 1`` along z.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import ConvexHull
from torch import Tensor

from posenet.geometry.checks import (
    RIGID_TOLERANCE,
    is_rigid_transform,
    last_row_error,
    nearest_rotation,
    orthogonality_error,
)

__all__ = ["box3d_iou", "box_corners"]

_CORNER_SIGNS = np.array([[x, y, z] for x in (-1.0, 1.0) for y in (-1.0, 1.0) for z in (-1.0, 1.0)])
# The 12 edges: corners whose indices differ in exactly one bit, (start, end) with start < end.
_EDGES = np.array([(k, k | bit) for bit in (4, 2, 1) for k in range(8) if not k & bit])
# Points closer than this share of the box size to a face count as on it: covers the rounding
# of composing two poses (about 1e-16) with a wide margin, and moves a volume by about as much.
_RELATIVE_TOLERANCE = 1e-9

ArrayLike = Tensor | np.ndarray


def box_corners(size: ArrayLike, pose: ArrayLike | None = None) -> ArrayLike:
    """The 8 corners of boxes centred at the origin of their pose.

    Args:
        size: full side lengths, shape (..., 3), metres.
        pose: transforms ``[A t; 0 1]``, shape (..., 4, 4), applied as ``x = A p + t`` (the top
            3x4 block; a rigid pose or a similarity ``s R``); None leaves the box at the origin.

    Returns:
        Corners, shape (..., 8, 3), in the order of the module's Convention; a tensor when
        ``size`` is a tensor (differentiable), else a numpy array.

    Example:
        >>> box_corners(np.array([2.0, 4.0, 6.0]))[[0, 7]]
        array([[-1., -2., -3.],
               [ 1.,  2.,  3.]])
    """
    is_tensor = isinstance(size, Tensor)
    if not is_tensor:
        size = np.asarray(size, dtype=np.float64)
        pose = None if pose is None else np.asarray(pose, dtype=np.float64)
    if size.shape[-1:] != (3,):
        raise ValueError(f"size: expected shape (..., 3), got {tuple(size.shape)}")
    if pose is not None and pose.shape[-2:] != (4, 4):
        raise ValueError(f"pose: expected shape (..., 4, 4), got {tuple(pose.shape)}")
    if is_tensor:
        if pose is not None and not isinstance(pose, Tensor):
            pose = torch.as_tensor(pose, dtype=size.dtype, device=size.device)
        signs = torch.as_tensor(_CORNER_SIGNS, dtype=size.dtype, device=size.device)
        corners = signs * (0.5 * size).unsqueeze(-2)
        if pose is None:
            return corners
        return corners @ pose[..., :3, :3].transpose(-1, -2) + pose[..., None, :3, 3]
    corners = _CORNER_SIGNS * (0.5 * size)[..., None, :]
    if pose is None:
        return corners
    return corners @ np.swapaxes(pose[..., :3, :3], -1, -2) + pose[..., None, :3, 3]


def _as_float64(name: str, value: ArrayLike, tail: tuple[int, ...]) -> np.ndarray:
    array = (
        value.detach().cpu().double().numpy()
        if isinstance(value, Tensor)
        else np.asarray(value, dtype=np.float64)
    )
    if array.shape[array.ndim - len(tail) :] != tail or array.ndim < len(tail):
        expected = ", ".join(["..."] + [str(n) for n in tail])
        raise ValueError(f"{name}: expected shape ({expected}), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name}: contains NaN or infinite values")
    return array


def _check_rigid(name: str, pose: np.ndarray) -> None:
    if not is_rigid_transform(pose):
        raise ValueError(
            f"{name}: expected rigid poses [R t; 0 1] with R a rotation (orthonormal, det +1), "
            f"got rotation orthogonality error {orthogonality_error(pose[..., :3, :3]):.3g} and "
            f"bottom rows up to {last_row_error(pose):.3g} from [0 0 0 1] (tolerance "
            f"{RIGID_TOLERANCE:g})"
        )


def _edge_face_points(
    corners_other: np.ndarray, half: np.ndarray, corners_here: np.ndarray, tolerance: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Where the edges of one box cross the faces of an axis-aligned box ``[-half, half]``.

    Args:
        corners_other: corners of the other box in the axis-aligned box's frame, (P, 8, 3).
        half: half sizes of the axis-aligned box, (P, 3).
        corners_here: the same corners in the frame the points are wanted in, (P, 8, 3).
        tolerance: absolute tolerance per pair, (P,).

    Returns:
        Crossing points in the wanted frame, (P, 72, 3), and whether each lies on a face, (P, 72).
    """
    start, end = corners_other[:, _EDGES[:, 0]], corners_other[:, _EDGES[:, 1]]
    start_here, end_here = corners_here[:, _EDGES[:, 0]], corners_here[:, _EDGES[:, 1]]
    direction = end - start
    points, valid = [], []
    for axis in range(3):
        for side in (-1.0, 1.0):
            plane = side * half[:, None, axis]
            along = direction[..., axis]
            parallel = np.abs(along) <= 1e-12 * np.abs(direction).sum(-1)
            fraction = (plane - start[..., axis]) / np.where(parallel, 1.0, along)
            on_edge = ~parallel & (fraction >= 0.0) & (fraction <= 1.0)
            crossing = start + fraction[..., None] * direction
            others = [a for a in range(3) if a != axis]
            inside = np.all(
                np.abs(crossing[..., others]) <= half[:, None, others] + tolerance[:, None, None],
                axis=-1,
            )
            points.append(start_here + fraction[..., None] * (end_here - start_here))
            valid.append(on_edge & inside)
    return np.concatenate(points, axis=1), np.concatenate(valid, axis=1)


def _hull_volume(points: np.ndarray, scale: float) -> float:
    """Volume of the convex hull of points that all lie in the intersection; 0 when flat."""
    if len(points) < 4:
        return 0.0
    centred = points - points.mean(axis=0)
    # A touching contact (a face, an edge or a corner) leaves a flat or empty set of points.
    if np.linalg.svd(centred, compute_uv=False)[-1] <= _RELATIVE_TOLERANCE * scale:
        return 0.0
    return float(ConvexHull(points).volume)


def _intersection_volumes(
    rotation_a: np.ndarray,
    translation_a: np.ndarray,
    half_a: np.ndarray,
    rotation_b: np.ndarray,
    translation_b: np.ndarray,
    half_b: np.ndarray,
) -> np.ndarray:
    """Exact intersection volume of P pairs of oriented boxes, all arrays (P, ...)."""
    # Everything happens in box A's frame, where A is [-half_a, half_a].
    relative_rotation = np.swapaxes(rotation_a, -1, -2) @ rotation_b
    relative_translation = np.einsum("pji,pj->pi", rotation_a, translation_b - translation_a)
    local_a = _CORNER_SIGNS * half_a[:, None, :]
    local_b = _CORNER_SIGNS * half_b[:, None, :]
    b_in_a = local_b @ np.swapaxes(relative_rotation, -1, -2) + relative_translation[:, None]
    a_in_b = (local_a - relative_translation[:, None]) @ relative_rotation
    tolerance = _RELATIVE_TOLERANCE * np.maximum(half_a.max(-1), half_b.max(-1))
    a_inside_b = np.all(np.abs(a_in_b) <= half_b[:, None] + tolerance[:, None, None], axis=-1)
    b_inside_a = np.all(np.abs(b_in_a) <= half_a[:, None] + tolerance[:, None, None], axis=-1)
    a_edges_points, a_edges_valid = _edge_face_points(a_in_b, half_b, local_a, tolerance)
    b_edges_points, b_edges_valid = _edge_face_points(b_in_a, half_a, b_in_a, tolerance)
    candidates = np.concatenate([local_a, b_in_a, a_edges_points, b_edges_points], axis=1)
    valid = np.concatenate([a_inside_b, b_inside_a, a_edges_valid, b_edges_valid], axis=1)
    volume_a, volume_b = 8.0 * half_a.prod(-1), 8.0 * half_b.prod(-1)
    volumes = np.zeros(len(half_a))
    for pair in range(len(half_a)):
        if b_inside_a[pair].all():
            volumes[pair] = volume_b[pair]
        elif a_inside_b[pair].all():
            volumes[pair] = volume_a[pair]
        elif valid[pair].any():
            scale = 2.0 * max(half_a[pair].max(), half_b[pair].max())
            volumes[pair] = _hull_volume(candidates[pair, valid[pair]], scale)
    return np.minimum(volumes, np.minimum(volume_a, volume_b))


def box3d_iou(
    pose_a: ArrayLike, size_a: ArrayLike, pose_b: ArrayLike, size_b: ArrayLike
) -> ArrayLike:
    """Exact intersection over union of pairs of oriented 3D boxes.

    The intersection of two boxes is a convex polytope whose vertices are corners of one box
    inside the other or crossings of one box's edges with the other's faces; its volume is that
    of the convex hull of those points (scipy.spatial.ConvexHull). Disjoint and touching boxes
    give 0, identical boxes 1, a box inside another the ratio of their volumes.

    Args:
        pose_a: poses of the first boxes, shape (..., 4, 4), rigid, box centred at the origin.
        size_a: full side lengths of the first boxes, shape (..., 3), metres, positive.
        pose_b: poses of the second boxes, shape (..., 4, 4).
        size_b: full side lengths of the second boxes, shape (..., 3).

    Returns:
        IoU in [0, 1], shape (...) (the leading dimensions broadcast); a tensor in the dtype and
        on the device of the first tensor input when any input is a tensor, else a float64
        numpy array. Not differentiable.

    Raises:
        ValueError: on wrong shapes, NaN or infinite values, non-rigid poses or sizes that are
            not positive.

    Note:
        Computed in float64 with numpy and scipy, vectorised over pairs except for one convex
        hull per pair that overlaps partially (about 0.3 ms each); pairs where one box lies
        inside the other or that do not meet skip the hull.

    Example:
        >>> cube = np.array([0.1, 0.1, 0.1])
        >>> shifted = np.eye(4)
        >>> shifted[0, 3] = 0.05
        >>> round(float(box3d_iou(np.eye(4), cube, shifted, cube)), 6)
        0.333333
    """
    inputs = (pose_a, size_a, pose_b, size_b)
    reference = next((value for value in inputs if isinstance(value, Tensor)), None)
    poses = [_as_float64(name, p, (4, 4)) for name, p in (("pose_a", pose_a), ("pose_b", pose_b))]
    sizes = [_as_float64(name, s, (3,)) for name, s in (("size_a", size_a), ("size_b", size_b))]
    for name, pose in zip(("pose_a", "pose_b"), poses):
        _check_rigid(name, pose)
    for name, size in zip(("size_a", "size_b"), sizes):
        if np.any(size <= 0.0):
            raise ValueError(
                f"{name}: expected positive side lengths, got minimum {size.min():.3g}"
            )
    try:
        lead = np.broadcast_shapes(
            poses[0].shape[:-2], sizes[0].shape[:-1], poses[1].shape[:-2], sizes[1].shape[:-1]
        )
    except ValueError as error:
        raise ValueError(
            "pose_a, size_a, pose_b, size_b: leading dimensions do not broadcast: "
            f"{poses[0].shape}, {sizes[0].shape}, {poses[1].shape}, {sizes[1].shape}"
        ) from error
    pose_a_flat, pose_b_flat = (np.broadcast_to(p, (*lead, 4, 4)).reshape(-1, 4, 4) for p in poses)
    half_a, half_b = (0.5 * np.broadcast_to(s, (*lead, 3)).reshape(-1, 3) for s in sizes)
    # Poses rounded to float32 are orthonormal to about 1e-7 only; left as they are, the two
    # boxes' frames disagree by more than the face tolerance and vertices of the intersection
    # would be missed.
    intersection = _intersection_volumes(
        nearest_rotation(pose_a_flat[:, :3, :3]),
        pose_a_flat[:, :3, 3],
        half_a,
        nearest_rotation(pose_b_flat[:, :3, :3]),
        pose_b_flat[:, :3, 3],
        half_b,
    )
    union = 8.0 * half_a.prod(-1) + 8.0 * half_b.prod(-1) - intersection
    iou = np.clip(intersection / union, 0.0, 1.0).reshape(lead)
    if reference is None:
        return iou
    dtype = reference.dtype if reference.is_floating_point() else torch.get_default_dtype()
    return torch.as_tensor(iou, dtype=dtype, device=reference.device)
