"""Depth as a network input: the crop's camera points, centred and scaled like the crop itself.

An RGB crop is normalised for the object's distance and image position by the crop box (the
dynamic zoom-in): its pixels cover the object at about the same size whatever its depth. The
depth channels get the same invariance: camera points relative to a reference point on the
object, divided by the crop's side in metres at that depth, so an object twice as far gives the
same input. Without the reference the input would carry the absolute depth (0.5 to 1.5 m), which
says nothing about the object's shape.

Channels, per label pixel: ``(x, y, z) - p_ref`` over ``L z_ref / f`` (clamped to [-2, 2], so
that a distant background does not dominate) and a validity channel (1 where the depth is
known). ``z_ref`` is the median depth of the valid pixels of the central half of the crop, where
the object is; ``p_ref`` is the crop centre back-projected to ``z_ref``.

Convention:
    Camera points in the OpenCV frame (x right, y down, z forward), metres, 0 where the depth is
    missing, as :class:`posenet.data.crop_dataset.ObjectCropDataset` gives them in ``points``.
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["INPUTS", "DEPTH_CHANNELS", "depth_input", "input_channels", "network_input"]

INPUTS = ("rgb", "rgbd")
DEPTH_CHANNELS = 4
_CLAMP = 2.0


def input_channels(inputs: str) -> int:
    """Channels of the network input for ``inputs`` (one of :data:`INPUTS`)."""
    if inputs not in INPUTS:
        raise ValueError(f"inputs: unknown kind {inputs!r}; expected one of {list(INPUTS)}")
    return 3 + (DEPTH_CHANNELS if inputs == "rgbd" else 0)


def depth_input(points: Tensor, K_crop: Tensor) -> Tensor:
    """Normalised depth channels of crops.

    Args:
        points: camera points of the crop's depth, shape (B, 3, L, L), metres, 0 where missing.
        K_crop: intrinsics of the L x L crop, shape (B, 3, 3).

    Returns:
        (B, 4, L, L): relative coordinates (three channels, see the module docstring) and the
        validity mask. A crop without any valid central depth gets zeros.

    Example:
        >>> K = torch.tensor([[[32.0, 0.0, 15.5], [0.0, 32.0, 15.5], [0.0, 0.0, 1.0]]])
        >>> points = torch.zeros(1, 3, 32, 32)
        >>> points[:, 2] = 0.8
        >>> x = depth_input(points, K)
        >>> x.shape, float(x[0, 2].abs().max()), float(x[0, 3].min())
        (torch.Size([1, 4, 32, 32]), 0.0, 1.0)
    """
    if points.dim() != 4 or points.shape[1] != 3 or points.shape[-1] != points.shape[-2]:
        raise ValueError(f"points: expected shape (B, 3, L, L), got {tuple(points.shape)}")
    if K_crop.shape != (points.shape[0], 3, 3):
        raise ValueError(
            f"K_crop: expected shape ({points.shape[0]}, 3, 3), got {tuple(K_crop.shape)}"
        )
    size = points.shape[-1]
    valid = points[:, 2] > 0  # (B, L, L)
    quarter = size // 4
    central = points[:, 2, quarter : size - quarter, quarter : size - quarter]
    z = torch.where(central > 0, central, torch.full_like(central, float("nan"))).flatten(1)
    z_ref = torch.nanmedian(z, dim=1).values  # (B,), NaN without valid depth
    found = torch.isfinite(z_ref)
    z_ref = torch.where(found, z_ref, torch.ones_like(z_ref))
    K_crop = K_crop.to(points.dtype)
    fx, fy, cx, cy = K_crop[:, 0, 0], K_crop[:, 1, 1], K_crop[:, 0, 2], K_crop[:, 1, 2]
    centre = (size - 1) / 2.0
    reference = torch.stack([(centre - cx) / fx * z_ref, (centre - cy) / fy * z_ref, z_ref], dim=-1)
    width = size * z_ref / fx  # the crop's side in metres at the reference depth
    relative = (points - reference[:, :, None, None]) / width[:, None, None, None]
    relative = relative.clamp(-_CLAMP, _CLAMP)
    keep = (valid & found[:, None, None]).unsqueeze(1).to(points.dtype)
    return torch.cat([relative * keep, keep], dim=1)


def network_input(
    image: Tensor, inputs: str, points: Tensor | None = None, K_crop: Tensor | None = None
) -> Tensor:
    """The network input of a model with ``inputs`` ("rgb" or "rgbd").

    Args:
        image: normalised RGB crops, shape (B, 3, S, S).
        inputs: "rgb" returns ``image``; "rgbd" appends the :func:`depth_input` channels,
            upsampled (nearest) from the label resolution to the crop's.
        points: camera points of the crops at the label resolution, (B, 3, L, L), for "rgbd".
        K_crop: intrinsics of the label-resolution crops, (B, 3, 3), for "rgbd".

    Returns:
        (B, :func:`input_channels`, S, S).
    """
    input_channels(inputs)
    if inputs == "rgb":
        return image
    if points is None or K_crop is None:
        raise ValueError(
            "points, K_crop: a model with inputs='rgbd' needs the crop's depth points and "
            "intrinsics"
        )
    depth = depth_input(points.to(image.dtype), K_crop)
    return torch.cat(
        [image, torch.nn.functional.interpolate(depth, size=image.shape[-2:], mode="nearest")],
        dim=1,
    )
