"""Drawing grasps on images: the gripper's boxes as wireframes at their camera-frame poses.

Convention:
    OpenCV camera (x right, y down, z forward), pinhole intrinsics ``K``; pixel column u has its
    centre at u (OpenCV's convention). Colours are given in the image's own channel order (RGB
    for posenet's images).
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
import torch

from posenet.grasp.grasps import Grasps
from posenet.grasp.gripper import ParallelJawGripper, box_corners

__all__ = ["draw_grasps", "gripper_wireframes"]

# The 12 edges of a box, as pairs of box_corners indices differing in one bit.
_EDGES = np.array(
    [(a, a | bit) for bit in (1, 2, 4) for a in range(8) if not a & bit], dtype=np.int64
)
_SUBPIXEL_BITS = 4


def gripper_wireframes(
    grasps: Grasps, gripper: ParallelJawGripper | str | dict | None = None
) -> np.ndarray:
    """End points of the gripper boxes' edges in the grasps' frame.

    Args:
        grasps: G grasps.
        gripper: the gripper (None: the grasps' own, else the default).

    Returns:
        segments of shape (G, 36, 2, 3): 3 boxes x 12 edges, two end points each.
    """
    gripper = ParallelJawGripper.from_config(gripper if gripper is not None else grasps.gripper)
    lower, upper = gripper.box_bounds(
        torch.as_tensor(grasps.widths), torch.as_tensor(grasps.depths)
    )
    lower, upper = lower.numpy(), upper.numpy()
    corners = box_corners(lower, upper)  # (G, 3, 8, 3)
    world = (
        np.einsum("gij,gbkj->gbki", grasps.poses[:, :3, :3], corners)
        + grasps.poses[:, None, None, :3, 3]
    )
    return world[:, :, _EDGES].reshape(len(grasps), -1, 2, 3)


def draw_grasps(
    image: np.ndarray,
    grasps_cam: Grasps,
    K: np.ndarray,
    gripper: ParallelJawGripper | str | dict | None = None,
    colors: Sequence[int] | np.ndarray = (0, 200, 0),
    thickness: int = 2,
) -> np.ndarray:
    """Draw each grasp's gripper outline on a copy of ``image``.

    Args:
        image: (H, W, 3) uint8 image.
        grasps_cam: grasps in the camera frame.
        K: camera intrinsics, (3, 3).
        gripper: the gripper (None: the grasps' own, else the default).
        colors: one colour (3,) for all grasps or one per grasp (G, 3), 0-255.
        thickness: line thickness in pixels.

    Returns:
        the drawn image, (H, W, 3) uint8; grasps with a point behind the camera are skipped.
    """
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(
            f"image: expected an (H, W, 3) uint8 array, got shape {image.shape} "
            f"and dtype {image.dtype}"
        )
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(
            f"K: expected finite (3, 3) intrinsics with positive focal lengths, got {K.tolist()}"
        )
    if not isinstance(grasps_cam, Grasps):
        raise ValueError(f"grasps_cam: expected a Grasps, got {type(grasps_cam).__name__}")
    if isinstance(thickness, bool) or not isinstance(thickness, int) or thickness < 1:
        raise ValueError(f"thickness: expected a positive integer, got {thickness!r}")
    palette = np.asarray(colors, dtype=np.float64)
    if palette.shape == (3,):
        palette = np.broadcast_to(palette, (len(grasps_cam), 3))
    if palette.shape != (len(grasps_cam), 3) or np.any(palette < 0) or np.any(palette > 255):
        raise ValueError(
            f"colors: expected (3,) or ({len(grasps_cam)}, 3) values in [0, 255], "
            f"got shape {palette.shape}"
        )
    canvas = image.copy()
    if len(grasps_cam) == 0:
        return canvas
    segments = gripper_wireframes(grasps_cam, gripper)
    depth = segments[..., 2]
    pixels = segments @ K.T
    scale = 1 << _SUBPIXEL_BITS
    for g in range(len(grasps_cam)):
        if np.any(depth[g] <= 1e-6):
            continue
        uv = pixels[g, ..., :2] / pixels[g, ..., 2:3]
        # Fixed-point end points keep sub-pixel accuracy; they must stay inside int32.
        fixed = np.round(np.clip(uv, -1e6, 1e6) * scale).astype(np.int64)
        color = tuple(float(c) for c in palette[g])
        for start, end in fixed:
            cv2.line(
                canvas,
                tuple(int(v) for v in start),
                tuple(int(v) for v in end),
                color,
                thickness,
                cv2.LINE_AA,
                _SUBPIXEL_BITS,
            )
    return canvas
