"""Pinhole camera: back-projection of depth maps, projection of points, intrinsics of crops.

Every function takes numpy arrays or torch tensors and returns the type of its main input
(``depth``, ``points`` or ``K``): numpy in, numpy out; torch in, torch out (same device). The
intrinsics may be of either type; they are converted to the main input's dtype and device.

Convention:
    OpenCV camera frame (x right, y down, z forward) and OpenCV pixel coordinates: the centre of
    the pixel in column ``i`` and row ``j`` is at ``(u, v) = (i, j)``, so an image of width W
    spans ``u`` in [-0.5, W - 0.5]. ``K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` maps a camera
    point ``(x, y, z)`` to ``u = (fx x + s y) / z + cx``, ``v = fy y / z + cy``. Depth is the z
    coordinate in metres (not the distance along the ray); 0 or NaN marks a missing value.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from posenet.geometry.checks import as_tensor

if TYPE_CHECKING:
    from torch import Tensor

    ArrayLike = np.ndarray | Tensor

# torch is imported inside the functions: the dataset generator's worker processes need only
# the constants below and start 2 s sooner without it.

__all__ = [
    "DEFAULT_IMAGE_SIZE",
    "DEFAULT_K",
    "backproject_depth",
    "crop_intrinsics",
    "crop_transform",
    "depth_to_point_map",
    "project_points",
]

DEFAULT_K: np.ndarray = np.array(
    [[577.5, 0.0, 319.5], [0.0, 577.5, 239.5], [0.0, 0.0, 1.0]], dtype=np.float64
)
"""Intrinsics of NOCS CAMERA, the default camera (3, 3), float64."""
DEFAULT_K.setflags(write=False)

DEFAULT_IMAGE_SIZE: tuple[int, int] = (480, 640)
"""Default image size as (H, W)."""


def _floating(x: Tensor, name: str, hint: str = "") -> Tensor:
    if x.is_floating_point():
        return x
    raise ValueError(f"{name}: expected a floating-point array{hint}, got dtype {x.dtype}")


def _like(result: Tensor, template: ArrayLike) -> ArrayLike:
    from torch import Tensor

    return result if isinstance(template, Tensor) else result.numpy()


def _intrinsics(K: ArrayLike, like: Tensor) -> Tensor:
    """``K`` as a tensor of ``like``'s float dtype and device, checked, shape (..., 3, 3)."""
    import torch

    K = as_tensor(K, "K")
    if K.dim() < 2 or K.shape[-2:] != (3, 3):
        raise ValueError(f"K: expected shape (..., 3, 3), got {tuple(K.shape)}")
    K = K.to(dtype=like.dtype if like.is_floating_point() else torch.float64, device=like.device)
    if not bool(torch.isfinite(K).all()):
        raise ValueError("K: expected finite values, got NaN or inf")
    if bool((K[..., 0, 0] <= 0).any() | (K[..., 1, 1] <= 0).any()):
        raise ValueError("K: expected positive focal lengths fx = K[0, 0] and fy = K[1, 1]")
    bottom = torch.tensor([0.0, 0.0, 1.0], dtype=K.dtype, device=K.device)
    if bool((K[..., 2, :] != bottom).any() | (K[..., 1, 0] != 0).any()):
        raise ValueError("K: expected an upper-triangular pinhole matrix with last row [0, 0, 1]")
    return K


def _check_depth(depth: Tensor) -> None:
    if bool((depth < 0).any()):
        raise ValueError(
            "depth: expected z in metres >= 0 (0 or NaN for missing), got negative values; an "
            "OpenGL depth (negative z) must be negated"
        )


def _pixels_to_points(u: Tensor, v: Tensor, z: Tensor, K: Tensor) -> Tensor:
    import torch

    fx, skew, cx = K[..., 0, 0], K[..., 0, 1], K[..., 0, 2]
    fy, cy = K[..., 1, 1], K[..., 1, 2]
    y = (v - cy) / fy
    x = (u - cx - skew * y) / fx
    return torch.stack([x * z, y * z, z], dim=-1)


def backproject_depth(depth: ArrayLike, K: ArrayLike, mask: ArrayLike | None = None) -> ArrayLike:
    """Camera-frame points of the valid pixels of one depth map.

    A pixel is valid where its depth is finite and positive and, if given, ``mask`` is True.
    The points come in row-major pixel order, the order of ``depth[valid]``, so per-pixel data
    (NOCS, colours) pair with them as ``nocs[valid]`` with the same ``valid``.

    Args:
        depth: z in metres, shape (H, W), floating point; 0 or NaN for missing.
        K: intrinsics, shape (3, 3).
        mask: pixels to keep, shape (H, W) bool (an instance mask), or None.

    Returns:
        points, shape (N, 3), in the array type and dtype of ``depth``.

    Raises:
        ValueError: wrong shapes or dtypes, integer depth (convert millimetres to metres
            first), negative depth, invalid ``K``.

    Example:
        >>> depth = np.full((480, 640), 2.0, dtype=np.float32)
        >>> backproject_depth(depth, DEFAULT_K)[0]  # pixel (0, 0)
        array([-1.1064935 , -0.82943726,  2.        ], dtype=float32)
    """
    import torch

    d = _floating(as_tensor(depth, "depth"), "depth", " of metres")
    if d.dim() != 2:
        raise ValueError(f"depth: expected shape (H, W), got {tuple(d.shape)}")
    Kt = _intrinsics(K, d)
    if Kt.dim() != 2:
        raise ValueError(f"K: expected shape (3, 3) for one depth map, got {tuple(Kt.shape)}")
    _check_depth(d)
    valid = torch.isfinite(d) & (d > 0)
    if mask is not None:
        m = as_tensor(mask, "mask").to(d.device)
        if m.dtype != torch.bool or m.shape != d.shape:
            raise ValueError(
                f"mask: expected a bool array of shape {tuple(d.shape)}, "
                f"got {m.dtype} {tuple(m.shape)}"
            )
        valid &= m
    rows, cols = torch.nonzero(valid, as_tuple=True)
    points = _pixels_to_points(cols.to(d.dtype), rows.to(d.dtype), d[rows, cols], Kt)
    return _like(points, depth)


def depth_to_point_map(depth: ArrayLike, K: ArrayLike) -> ArrayLike:
    """The camera-frame point of every pixel: a dense, batched back-projection.

    Missing depths stay missing: a depth of 0 gives the point (0, 0, 0) and NaN gives NaN, so
    callers mask with ``depth > 0`` as for :func:`backproject_depth`.

    Args:
        depth: z in metres, shape (..., H, W), floating point.
        K: intrinsics, shape (..., 3, 3), broadcastable with the leading dims of ``depth``.

    Returns:
        points, shape (..., H, W, 3), in the array type and dtype of ``depth``.

    Raises:
        ValueError: wrong shapes or dtypes, negative depth, invalid ``K``.
    """
    import torch

    d = _floating(as_tensor(depth, "depth"), "depth", " of metres")
    if d.dim() < 2:
        raise ValueError(f"depth: expected shape (..., H, W), got {tuple(d.shape)}")
    Kt = _intrinsics(K, d)
    _check_depth(d)
    height, width = d.shape[-2:]
    v, u = torch.meshgrid(
        torch.arange(height, dtype=d.dtype, device=d.device),
        torch.arange(width, dtype=d.dtype, device=d.device),
        indexing="ij",
    )
    K_pixels = Kt[..., None, None, :, :]  # broadcast over H, W
    try:
        points = _pixels_to_points(u, v, d, K_pixels)
    except RuntimeError:
        raise ValueError(
            f"K: expected leading dims broadcastable with depth's {tuple(d.shape[:-2])}, "
            f"got {tuple(Kt.shape[:-2])}"
        ) from None
    return _like(points, depth)


def project_points(points: ArrayLike, K: ArrayLike) -> ArrayLike:
    """Pixel coordinates of camera-frame points.

    Args:
        points: camera-frame points, shape (..., N, 3).
        K: intrinsics, shape (..., 3, 3), broadcastable with the leading dims of ``points``.

    Returns:
        ``(u, v)`` pixel coordinates, shape (..., N, 2), in the array type and dtype of
        ``points``; NaN for points with z <= 0 (at or behind the camera plane), which have no
        image.

    Raises:
        ValueError: wrong shapes or dtypes, invalid ``K``.

    Convention:
        OpenCV pixels: the centre of column ``i`` is at ``u = i``; equal to
        ``cv2.projectPoints`` without distortion.
    """
    import torch

    p = _floating(as_tensor(points, "points"), "points")
    if p.dim() < 2 or p.shape[-1] != 3:
        raise ValueError(f"points: expected shape (..., N, 3), got {tuple(p.shape)}")
    Kt = _intrinsics(K, p)
    z = p[..., 2]
    in_front = z > 0
    z_safe = torch.where(in_front, z, 1.0)
    x, y = p[..., 0] / z_safe, p[..., 1] / z_safe
    Kt = Kt[..., None, :, :]  # broadcast over N
    u = Kt[..., 0, 0] * x + Kt[..., 0, 1] * y + Kt[..., 0, 2]
    v = Kt[..., 1, 1] * y + Kt[..., 1, 2]
    pixels = torch.stack([u, v], dim=-1)
    pixels = torch.where(in_front[..., None], pixels, torch.nan)
    return _like(pixels, points)


def crop_transform(box: ArrayLike, output_size: Sequence[int]) -> ArrayLike:
    """The pixel map of a crop-and-resize: source ``(u, v, 1)`` to output ``(u', v', 1)``.

    The output image of size (h, w) covers exactly the box: output pixel ``j`` spans
    ``[x0 + j / sx, x0 + (j + 1) / sx]`` with ``sx = w / (x1 - x0)``, so its centre is at
    ``x0 + (j + 0.5) / sx``, and a source point at ``u`` lands at ``u' = sx (u - x0) - 0.5``
    (rows likewise). The first two rows are the matrix ``cv2.warpAffine`` takes to produce the
    crop from the full image.

    Args:
        box: ``(x0, y0, x1, y1)`` in the continuous pixel coordinates of the module
            convention, shape (..., 4), with x1 > x0 and y1 > y0. The numpy slice
            ``image[r0:r1, c0:c1]`` is the box ``(c0 - 0.5, r0 - 0.5, c1 - 0.5, r1 - 0.5)``.
        output_size: ``(h, w)`` of the resized crop, positive ints.

    Returns:
        the map, shape (..., 3, 3), in the array type of ``box`` (float64 for integer boxes).

    Raises:
        ValueError: wrong shapes, empty or non-finite boxes, invalid sizes.
    """
    import torch

    b = as_tensor(box, "box")
    if not b.is_floating_point():
        b = b.to(torch.float64)
    if b.dim() < 1 or b.shape[-1] != 4:
        raise ValueError(f"box: expected shape (..., 4) as (x0, y0, x1, y1), got {tuple(b.shape)}")
    if not bool(torch.isfinite(b).all()):
        raise ValueError("box: expected finite values, got NaN or inf")
    x0, y0, x1, y1 = b.unbind(-1)
    if bool(((x1 <= x0) | (y1 <= y0)).any()):
        raise ValueError("box: expected x1 > x0 and y1 > y0, got an empty box")
    if len(output_size) != 2 or any(
        not isinstance(n, (int, np.integer)) or n < 1 for n in output_size
    ):
        raise ValueError(f"output_size: expected (h, w) positive ints, got {output_size!r}")
    height, width = output_size
    sx, sy = width / (x1 - x0), height / (y1 - y0)
    zero, one = torch.zeros_like(sx), torch.ones_like(sx)
    rows = [
        torch.stack([sx, zero, -sx * x0 - 0.5], dim=-1),
        torch.stack([zero, sy, -sy * y0 - 0.5], dim=-1),
        torch.stack([zero, zero, one], dim=-1),
    ]
    return _like(torch.stack(rows, dim=-2), box)


def crop_intrinsics(K: ArrayLike, box: ArrayLike, output_size: Sequence[int]) -> ArrayLike:
    """The intrinsics of an image cropped to ``box`` and resized to ``output_size``.

    ``project_points(p, crop_intrinsics(K, box, size))`` is the position of ``p`` in the
    crop resized as :func:`crop_transform` describes (as ``cv2.resize`` of the slice, or
    ``torchvision.ops.roi_align(..., aligned=True)`` of the box shifted by +0.5).

    Args:
        K: intrinsics, shape (..., 3, 3).
        box: ``(x0, y0, x1, y1)`` continuous pixel coordinates, shape (..., 4); see
            :func:`crop_transform`.
        output_size: ``(h, w)`` of the resized crop.

    Returns:
        the crop's intrinsics, shape (..., 3, 3), in the array type of ``K``: ``fx' = sx fx``,
        ``s' = sx s``, ``cx' = sx (cx - x0) - 0.5``, ``fy' = sy fy``, ``cy' = sy (cy - y0) - 0.5``.

    Raises:
        ValueError: invalid ``K``, box or size.

    Example:
        >>> crop_intrinsics(DEFAULT_K, np.array([-0.5, -0.5, 639.5, 479.5]), (480, 640))[0]
        array([577.5,   0. , 319.5])
    """
    Kt = _intrinsics(K, _floating(as_tensor(K, "K"), "K"))
    transform = as_tensor(crop_transform(box, output_size), "box").to(Kt)
    return _like(transform @ Kt, K)
