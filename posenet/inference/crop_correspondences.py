"""From a zoomed-in crop's pixels back to the full image: correspondences for pose fitting.

A dense model predicts one coordinate per pixel of its L x L output grid, which covers the
square crop box of the full image (:mod:`posenet.data.crops`). Fitting needs, for each output
pixel, where it lies in the full image (PnP: the 2D point; with depth: the back-projected camera
point), and refinement needs the predicted mask at the full image's resolution.

Convention:
    OpenCV pixel coordinates, as :func:`posenet.geometry.camera.crop_transform`: the crop box
    ``(x0, y0, x1, y1) = (cu - S/2, cv - S/2, cu + S/2, cv + S/2)`` of centre ``(cu, cv)`` and side
    ``S`` resized to L x L maps a full-image point ``u`` to ``u' = (L / S) (u - x0) - 0.5``, so the
    centre of output pixel ``j`` is at ``u = x0 + (j + 0.5) S / L``. The depth of an output pixel
    is that of the full-image pixel nearest to its centre (nearest-neighbour, as the crop labels
    are sampled), and its camera point is that pixel's exact back-projection.
"""

from __future__ import annotations

import numpy as np

__all__ = ["crop_pixel_centers", "crop_mask_to_image", "crop_points"]


def _check_box(box_center: np.ndarray, box_size: float, size: int) -> tuple[np.ndarray, float]:
    center = np.asarray(box_center, dtype=np.float64).reshape(-1)
    if center.shape != (2,) or not np.all(np.isfinite(center)):
        raise ValueError(
            f"box_center: expected 2 finite pixel coordinates (u, v), got {box_center!r}"
        )
    side = float(box_size)
    if not (np.isfinite(side) and side > 0):
        raise ValueError(f"box_size: expected a positive side in pixels, got {box_size!r}")
    if isinstance(size, bool) or int(size) != size or size < 1:
        raise ValueError(f"size: expected a positive integer grid size, got {size!r}")
    return center, side


def crop_pixel_centers(box_center: np.ndarray, box_size: float, size: int) -> np.ndarray:
    """Full-image positions of the pixel centres of a crop resized to ``size`` x ``size``.

    Args:
        box_center: ``(u, v)`` centre of the square crop box, full-image pixels, shape (2,).
        box_size: side of the crop box, full-image pixels.
        size: side of the resized crop (the output grid), pixels.

    Returns:
        ``(u, v)`` of each output pixel's centre, shape (size, size, 2), float64; entry
        ``[i, j]`` is output row i, column j.
    """
    center, side = _check_box(box_center, box_size, size)
    steps = (np.arange(size, dtype=np.float64) + 0.5) * (side / size) - 0.5 * side
    v, u = np.meshgrid(center[1] + steps, center[0] + steps, indexing="ij")
    return np.stack([u, v], axis=-1)


def crop_points(
    point_map: np.ndarray, box_center: np.ndarray, box_size: float, size: int
) -> tuple[np.ndarray, np.ndarray]:
    """Camera points of the full-image pixels nearest to each output pixel of a crop.

    Args:
        point_map: camera point of every full-image pixel, shape (H, W, 3), as
            :func:`posenet.geometry.camera.depth_to_point_map` gives it (z = 0 or NaN where the
            depth is missing).
        box_center: ``(u, v)`` centre of the crop box, pixels, shape (2,).
        box_size: side of the crop box, pixels.
        size: side of the output grid.

    Returns:
        ``(points, valid)``: shape (size, size, 3) float64, zero where invalid, and (size, size)
        bool, True where the nearest pixel lies inside the image and has a positive finite depth.
    """
    point_map = np.asarray(point_map)
    if point_map.ndim != 3 or point_map.shape[-1] != 3:
        raise ValueError(f"point_map: expected shape (H, W, 3), got {point_map.shape}")
    height, width = point_map.shape[:2]
    pixels = crop_pixel_centers(box_center, box_size, size)
    # floor(x + 0.5) rounds half up, as cv2's nearest-neighbour warp of the crop labels.
    cols = np.floor(pixels[..., 0] + 0.5).astype(np.int64)
    rows = np.floor(pixels[..., 1] + 0.5).astype(np.int64)
    inside = (cols >= 0) & (cols < width) & (rows >= 0) & (rows < height)
    points = np.zeros((size, size, 3), dtype=np.float64)
    picked = point_map[rows[inside], cols[inside]].astype(np.float64)
    points[inside] = picked
    valid = np.zeros((size, size), dtype=bool)
    valid[inside] = np.isfinite(picked).all(-1) & (picked[:, 2] > 0)
    points[~valid] = 0.0
    return points, valid


def crop_mask_to_image(
    crop_mask: np.ndarray, box_center: np.ndarray, box_size: float, image_size: tuple[int, int]
) -> np.ndarray:
    """A mask on a crop's output grid, resampled to the full image (nearest neighbour).

    Args:
        crop_mask: mask on the output grid, shape (L, L) bool.
        box_center: ``(u, v)`` centre of the crop box, pixels, shape (2,).
        box_size: side of the crop box, pixels.
        image_size: ``(H, W)`` of the full image.

    Returns:
        the mask in the full image, shape (H, W) bool: a pixel is set when it lies inside the crop
        box and the output pixel containing its centre is set.
    """
    crop_mask = np.asarray(crop_mask)
    if crop_mask.ndim != 2 or crop_mask.shape[0] != crop_mask.shape[1] or crop_mask.dtype != bool:
        raise ValueError(
            f"crop_mask: expected a square (L, L) bool array, got {crop_mask.dtype} "
            f"{crop_mask.shape}"
        )
    size = crop_mask.shape[0]
    center, side = _check_box(box_center, box_size, size)
    height, width = (int(v) for v in image_size)
    if height < 1 or width < 1:
        raise ValueError(f"image_size: expected positive (H, W), got {image_size!r}")
    x0, y0 = center - 0.5 * side
    scale = size / side
    # Output pixel j spans u' in [j - 0.5, j + 0.5), i.e. floor(scale (u - x0)) = j.
    cols = np.arange(max(0, int(np.floor(x0))), min(width, int(np.ceil(x0 + side)) + 1))
    rows = np.arange(max(0, int(np.floor(y0))), min(height, int(np.ceil(y0 + side)) + 1))
    image = np.zeros((height, width), dtype=bool)
    if cols.size == 0 or rows.size == 0:
        return image
    j = np.floor(scale * (cols - x0)).astype(np.int64)
    i = np.floor(scale * (rows - y0)).astype(np.int64)
    keep_j, keep_i = (j >= 0) & (j < size), (i >= 0) & (i < size)
    cols, j, rows, i = cols[keep_j], j[keep_j], rows[keep_i], i[keep_i]
    image[np.ix_(rows, cols)] = crop_mask[np.ix_(i, j)]
    return image
