"""The object's point cloud as a network input: its depth points inside its mask, sampled to a
fixed count, centred on their centroid and scaled by a robust radius.

The crops of :class:`posenet.data.crop_dataset.ObjectCropDataset` carry, at label resolution,
the camera-frame points of the depth (``points``, (B, 3, L, L), 0 where the depth is missing)
and the object's visible mask (``mask``, (B, L, L)). A pixel is one of the object's points when
it lies on the mask and its depth is known and finite. Every sample is then brought to the same
size and position: a point network sees ``(x - centroid) / radius``, so an object twice as far
or twice as large gives the same input, and the pose is recovered from the network's outputs
with ``centroid`` and ``radius`` (:class:`posenet.models.point_pose.PointPose`).

Sampling: with at least ``num_points`` valid points, ``num_points`` distinct ones drawn
uniformly; with fewer, all of them and the rest drawn again with replacement (every point is
used at least once). With a ``seed`` (evaluation), every crop's draw comes from the same random
numbers, laid over its own pixels: a crop gives the same sample whatever the other crops of
its batch and their order. Otherwise the crops draw independently, from ``generator`` or from
torch's global generator.

The centroid is the mean of all valid points and the radius the ``radius_percentile`` quantile
(linear interpolation, as numpy's default) of their distances from it, both independent of the
draw. The 90th percentile ignores the few points of a mask edge that fall on the background
behind the object, which a maximum would follow.

A sample with fewer than ``min_points`` valid points, or a radius below ``min_radius`` (all
points at one place), is flagged invalid (``valid`` False): its points are zeros, its centroid
zero and its radius one, finite values a network can run on, and a model reports its pose as
failed. Nothing is silently replaced by a guess.

Convention:
    Camera frame as OpenCV (x right, y down, z forward), metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

__all__ = ["PointCloudSample", "check_sampling_options", "crop_point_cloud", "valid_crop_points"]


@dataclass(frozen=True)
class PointCloudSample:
    """Fixed-size point clouds of a batch of crops.

    Attributes:
        points: centred, scaled points ``(x - centroid) / radius``, (B, N, 3).
        centroid: mean of each sample's valid camera points, metres, (B, 3).
        radius: the robust radius of each sample, metres, (B,).
        valid: whether each sample had enough points to be used, bool (B,).
        count: valid points of each crop before sampling, int64 (B,).
        index: the crop pixel of each sampled point, an index into the flattened L x L grid,
            int64 (B, N); meaningful where ``valid``.
    """

    points: Tensor
    centroid: Tensor
    radius: Tensor
    valid: Tensor
    count: Tensor
    index: Tensor


def check_sampling_options(num_points: int, min_points: int, radius_percentile: float) -> None:
    """Refuse sampling options :func:`crop_point_cloud` cannot use, naming the argument (models
    call it at construction, before any data)."""
    if num_points < 1 or min_points < 1:
        raise ValueError(
            f"num_points, min_points: expected >= 1, got {num_points} and {min_points}"
        )
    if not 0.0 < radius_percentile <= 100.0:
        raise ValueError(f"radius_percentile: expected in (0, 100], got {radius_percentile}")


def valid_crop_points(points: Tensor, mask: Tensor) -> tuple[Tensor, Tensor]:
    """The crops' camera points as clouds over their pixels and which of them are the object's.

    Args:
        points: camera-frame points of the depth, metres, (B, 3, L, L), 0 where missing.
        mask: the object's visible mask, bool or {0, 1}, (B, L, L).

    Returns:
        the points (B, L*L, 3), zero where not valid, and the valid ones (B, L*L) bool: on the
        mask, with a known, finite, positive depth.
    """
    if points.dim() != 4 or points.shape[1] != 3:
        raise ValueError(f"points: expected shape (B, 3, L, L), got {tuple(points.shape)}")
    if mask.shape != (points.shape[0], *points.shape[2:]):
        raise ValueError(
            f"mask: expected shape {(points.shape[0], *points.shape[2:])} to match points "
            f"{tuple(points.shape)}, got {tuple(mask.shape)}"
        )
    cloud = points.flatten(2).transpose(1, 2)
    valid = mask.flatten(1).bool() & torch.isfinite(cloud).all(dim=-1) & (cloud[..., 2] > 0)
    return torch.where(valid[..., None], cloud, torch.zeros_like(cloud)), valid


def _quantile(sorted_values: Tensor, count: Tensor, q: float) -> Tensor:
    """The ``q`` quantile of the first ``count`` values of each sorted row, (B,); linear
    interpolation between order statistics (numpy's default)."""
    position = q * (count.clamp(min=1) - 1).to(sorted_values.dtype)
    low = position.floor().long()
    high = position.ceil().long()
    fraction = position - low.to(sorted_values.dtype)
    low_value = sorted_values.gather(1, low[:, None])[:, 0]
    high_value = sorted_values.gather(1, high[:, None])[:, 0]
    return low_value + fraction * (high_value - low_value)


def crop_point_cloud(
    points: Tensor,
    mask: Tensor,
    num_points: int = 1024,
    generator: torch.Generator | None = None,
    min_points: int = 16,
    radius_percentile: float = 90.0,
    min_radius: float = 1e-4,
    seed: int | None = None,
) -> PointCloudSample:
    """The object's point clouds of a batch of crops (see the module docstring).

    Args:
        points: camera-frame points of the depth, metres, (B, 3, L, L), 0 where missing.
        mask: the object's visible mask, bool or {0, 1}, (B, L, L).
        num_points: N, the points of every sample.
        generator: the random draw's generator when there is no ``seed``; None uses torch's
            global generator.
        min_points: samples with fewer valid points are flagged invalid.
        radius_percentile: percentile of the distances from the centroid taken as the radius.
        min_radius: samples with a smaller radius (metres) are flagged invalid.
        seed: draw every crop from the same numbers of a generator seeded with it (the same
            crop gives the same sample in any batch); ``generator`` is then not used.

    Returns:
        the samples: points (B, N, 3), centroid (B, 3), radius (B,), valid (B,), count (B,),
        index (B, N).
    """
    cloud, valid_point = valid_crop_points(points, mask)
    check_sampling_options(num_points, min_points, radius_percentile)
    batch = points.shape[0]
    count = valid_point.sum(dim=1)
    weights = valid_point.to(cloud.dtype)
    centroid = (cloud * weights[..., None]).sum(dim=1) / count.clamp(min=1)[:, None].to(cloud.dtype)
    distance = torch.linalg.vector_norm(cloud - centroid[:, None], dim=-1)
    distance = torch.where(valid_point, distance, torch.full_like(distance, float("inf")))
    radius = _quantile(distance.sort(dim=1).values, count, radius_percentile / 100.0)
    valid = (count >= min_points) & (radius >= min_radius)

    # Random keys put the valid points first, in a random order: the first N are a draw without
    # replacement, and a short sample repeats randomly chosen ones of its own.
    if seed is not None:
        generator = torch.Generator().manual_seed(int(seed))
        keys = torch.rand(cloud.shape[1], generator=generator).to(points.device)
        repeat = torch.rand(num_points, generator=generator).to(points.device)
        keys, repeat = keys.expand(cloud.shape[:2]), repeat.expand(batch, num_points)
    else:
        device = generator.device if generator is not None else points.device
        keys = torch.rand(cloud.shape[:2], generator=generator, device=device).to(points.device)
        repeat = torch.rand((batch, num_points), generator=generator, device=device)
        repeat = repeat.to(points.device)
    order = torch.where(valid_point, keys, keys + 2.0).argsort(dim=1)
    slots = torch.arange(num_points, device=points.device).expand(batch, num_points)
    repeat = (repeat * count.clamp(min=1)[:, None]).long().clamp(max=cloud.shape[1] - 1)
    pick = torch.where(slots < count[:, None], slots, repeat)
    index = order.gather(1, pick)
    sampled = cloud.gather(1, index[..., None].expand(-1, -1, 3))

    radius = torch.where(valid, radius, torch.ones_like(radius))
    centroid = torch.where(valid[:, None], centroid, torch.zeros_like(centroid))
    normalized = (sampled - centroid[:, None]) / radius[:, None, None]
    normalized = torch.where(valid[:, None, None], normalized, torch.zeros_like(normalized))
    return PointCloudSample(normalized, centroid, radius, valid, count, index)
