"""How a direct pose network parameterises a pose relative to its zoomed-in crop.

Translation (CDPN / GDR-Net's scale-invariant translation, "SITE"): the network predicts the
offset of the projected object origin from the crop centre in units of the crop size, and the
depth divided by the zoom ratio::

    o = project(t)                       projected object origin, pixels of the full image
    delta_xy = (o - box_center) / box_size
    delta_z = t_z / r,   r = zoom_size / box_size

so that the same object at twice the distance, seen half as large and zoomed in twice as much,
gives the same target. Rotation: an object off the optical axis is seen from the side; the
network sees the *allocentric* rotation, the egocentric one with that viewing rotation removed
(GDR-Net, "allocentric"), which depends on the crop's content only.

Convention:
    ``box_center`` and ``box_size`` are in the pixel coordinates of the full image (OpenCV: the
    centre of pixel column i is at u = i); ``box_size`` is the side of the square crop before
    resizing and ``zoom_size`` the side after. Rotations act on column vectors, x = R p + t.
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = [
    "translation_to_site",
    "site_to_ray",
    "site_to_translation",
    "viewing_rotation",
    "egocentric_to_allocentric",
    "allocentric_to_egocentric",
]


def _check_last(x: Tensor, size: int, name: str) -> None:
    if x.shape[-1] != size:
        raise ValueError(f"{name}: expected shape (..., {size}), got {tuple(x.shape)}")


def translation_to_site(
    t: Tensor, K: Tensor, box_center: Tensor, box_size: Tensor, zoom_size: float
) -> Tensor:
    """Scale-invariant translation targets ``(delta_x, delta_y, delta_z)`` of translations.

    Args:
        t: translations, camera frame, metres, shape (..., 3), with t_z > 0.
        K: intrinsics, shape (..., 3, 3).
        box_center: crop centres, pixels of the full image, shape (..., 2).
        box_size: crop sides, pixels of the full image, shape (...).
        zoom_size: side of the resized crop, pixels.

    Returns:
        the targets, shape (..., 3).
    """
    _check_last(t, 3, "t")
    _check_last(box_center, 2, "box_center")
    if bool((t[..., 2] <= 0).any()):
        raise ValueError("t: expected translations in front of the camera (t_z > 0)")
    projected = (K @ t.unsqueeze(-1)).squeeze(-1)
    pixel = projected[..., :2] / projected[..., 2:]
    offset = (pixel - box_center) / box_size.unsqueeze(-1)
    depth = t[..., 2] * box_size / zoom_size
    return torch.cat([offset, depth.unsqueeze(-1)], dim=-1)


def site_to_ray(site: Tensor, K: Tensor, box_center: Tensor, box_size: Tensor) -> Tensor:
    """The viewing ray ``K^-1 (u, v, 1)`` through the predicted object centre, shape (..., 3).

    Its z is 1 whatever the predicted depth, so the viewing rotation of a prediction is defined
    even when an untrained network predicts a depth <= 0.

    Args:
        site: ``(delta_x, delta_y, delta_z)``, shape (..., 3) (delta_z is not used).
        K: intrinsics, shape (..., 3, 3).
        box_center: crop centres, pixels of the full image, shape (..., 2).
        box_size: crop sides, pixels of the full image, shape (...).
    """
    _check_last(site, 3, "site")
    _check_last(box_center, 2, "box_center")
    pixel = box_center + site[..., :2] * box_size.unsqueeze(-1)
    homogeneous = torch.cat([pixel, torch.ones_like(pixel[..., :1])], dim=-1)
    return torch.linalg.solve(K, homogeneous.unsqueeze(-1)).squeeze(-1)


def site_to_translation(
    site: Tensor, K: Tensor, box_center: Tensor, box_size: Tensor, zoom_size: float
) -> Tensor:
    """Camera-frame translations of scale-invariant predictions (the inverse of
    :func:`translation_to_site`).

    Args:
        site: ``(delta_x, delta_y, delta_z)``, shape (..., 3).
        K: intrinsics, shape (..., 3, 3).
        box_center: crop centres, pixels of the full image, shape (..., 2).
        box_size: crop sides, pixels of the full image, shape (...).
        zoom_size: side of the resized crop, pixels.

    Returns:
        translations, metres, shape (..., 3).
    """
    depth = site[..., 2] * zoom_size / box_size
    # The ray K^-1 (u, v, 1) has z = 1, so scaling it by the depth gives the point at that depth.
    return site_to_ray(site, K, box_center, box_size) * depth.unsqueeze(-1)


def viewing_rotation(t: Tensor) -> Tensor:
    """The smallest rotation taking the optical axis (0, 0, 1) onto the direction of ``t``.

    Args:
        t: positions in front of the camera (t_z > 0) or rays through them, shape (..., 3).

    Returns:
        rotations, shape (..., 3, 3), differentiable in ``t``.
    """
    _check_last(t, 3, "t")
    direction = t / t.norm(dim=-1, keepdim=True)
    z = torch.zeros_like(direction)
    z[..., 2] = 1.0
    v = torch.linalg.cross(z, direction)
    c = direction[..., 2]
    zero = torch.zeros_like(c)
    vx, vy, vz = v.unbind(-1)
    skew = torch.stack([zero, -vz, vy, vz, zero, -vx, -vy, vx, zero], dim=-1).reshape(
        *v.shape[:-1], 3, 3
    )
    eye = torch.eye(3, dtype=t.dtype, device=t.device).expand_as(skew)
    # Rodrigues for unit vectors a -> b: I + [v]x + [v]x^2 / (1 + a.b); 1 + a.b > 1 for t_z > 0.
    return eye + skew + skew @ skew / (1.0 + c)[..., None, None]


def egocentric_to_allocentric(R: Tensor, t: Tensor) -> Tensor:
    """Allocentric rotations ``V(t)^T R`` of egocentric rotations ``R`` at positions ``t``.

    Args:
        R: egocentric rotations (camera frame), shape (..., 3, 3).
        t: object positions (or rays through them), camera frame, shape (..., 3).

    Returns:
        allocentric rotations, shape (..., 3, 3).
    """
    return viewing_rotation(t).transpose(-1, -2) @ R


def allocentric_to_egocentric(R_allo: Tensor, t: Tensor) -> Tensor:
    """Egocentric rotations ``V(t) R_allo`` of allocentric rotations at positions ``t``."""
    return viewing_rotation(t) @ R_allo
