"""Object-centric crops with dynamic zoom-in (CDPN / GDR-Net), keeping the crop's intrinsics.

A crop is a square box around an object's 2D box, enlarged by ``padding`` (1.5 in GDR-Net),
resized to a fixed size. During training the box is jittered ("dynamic zoom-in"): its centre
moves by up to ``shift_jitter`` times the object box's width and height and its side scales by
up to ``1 +- scale_jitter`` (0.25 and 0.25 in GDR-Net); at test time there is no jitter. The crop
keeps its intrinsics (:func:`posenet.geometry.camera.crop_intrinsics`), so a pose recovered in the
crop is a pose in the full camera and ``project_points(p, K_crop)`` lands on the crop's pixels
(:func:`posenet.geometry.camera.crop_intrinsics`' convention).

Convention:
    OpenCV pixel coordinates (the centre of pixel column i is at u = i). BOP-style boxes
    ``(x, y, w, h)`` cover the pixel columns x .. x + w - 1, that is the continuous span
    ``[x - 0.5, x + w - 0.5]``. Colour images are resampled bilinearly; labels (masks, depth,
    coordinates, camera points) with nearest-neighbour sampling, so every label value of a crop
    is the exact value of one source pixel.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["CropBox", "object_crop_box", "jitter_crop_box", "warp_crop"]


@dataclass(frozen=True)
class CropBox:
    """A square crop box in the full image.

    Attributes:
        center: ``(u, v)`` centre, pixels of the full image.
        size: side of the square, pixels of the full image.
    """

    center: tuple[float, float]
    size: float

    @property
    def corners(self) -> np.ndarray:
        """``(x0, y0, x1, y1)`` continuous pixel coordinates, shape (4,)."""
        u, v = self.center
        half = 0.5 * self.size
        return np.array([u - half, v - half, u + half, v + half], dtype=np.float64)

    def transform(self, output_size: int) -> np.ndarray:
        """The pixel map (3, 3) from the full image to this crop resized to ``output_size``.

        The map of :func:`posenet.geometry.camera.crop_transform` (``u' = s (u - x0) - 0.5``),
        computed in numpy: the torch path costs more than the warp itself at crop sizes.
        """
        x0, y0, x1, _ = self.corners
        scale = output_size / (x1 - x0)
        return np.array(
            [[scale, 0.0, -scale * x0 - 0.5], [0.0, scale, -scale * y0 - 0.5], [0.0, 0.0, 1.0]]
        )

    def intrinsics(self, K: np.ndarray, output_size: int) -> np.ndarray:
        """The intrinsics (3, 3) of this crop resized to ``output_size`` x ``output_size``, as
        :func:`posenet.geometry.camera.crop_intrinsics` gives them."""
        return self.transform(output_size) @ np.asarray(K, dtype=np.float64)


def object_crop_box(bbox: Sequence[float], padding: float = 1.5, min_size: float = 8.0) -> CropBox:
    """The square crop box around an object's 2D box.

    Args:
        bbox: ``(x, y, w, h)`` BOP-style box, pixels.
        padding: side of the crop over the box's larger side.
        min_size: smallest crop side, pixels (tiny boxes would be blown up to noise).

    Returns:
        the crop box.
    """
    x, y, w, h = (float(v) for v in bbox)
    if not (w > 0 and h > 0) or not np.all(np.isfinite([x, y, w, h])):
        raise ValueError(f"bbox: expected (x, y, w, h) with w > 0 and h > 0, got {tuple(bbox)}")
    if not padding > 0:
        raise ValueError(f"padding: expected > 0, got {padding}")
    center = (x + 0.5 * w - 0.5, y + 0.5 * h - 0.5)
    return CropBox(center=center, size=max(min_size, padding * max(w, h)))


def jitter_crop_box(
    box: CropBox,
    bbox: Sequence[float],
    rng: np.random.Generator,
    scale_jitter: float = 0.25,
    shift_jitter: float = 0.25,
) -> CropBox:
    """Dynamic zoom-in: the crop box with a random shift and scale.

    Args:
        box: the unjittered crop box.
        bbox: the object's ``(x, y, w, h)`` box; shifts are fractions of its width and height.
        rng: the random generator (seeded by the caller).
        scale_jitter: the side is multiplied by a factor uniform in [1 - s, 1 + s].
        shift_jitter: the centre moves by up to this fraction of w (in u) and h (in v).

    Returns:
        the jittered box.
    """
    if not 0 <= scale_jitter < 1 or shift_jitter < 0:
        raise ValueError(
            f"scale_jitter, shift_jitter: expected 0 <= scale < 1 and shift >= 0, "
            f"got {scale_jitter} and {shift_jitter}"
        )
    _, _, w, h = (float(v) for v in bbox)
    du, dv = rng.uniform(-shift_jitter, shift_jitter, size=2) * (w, h)
    factor = rng.uniform(1.0 - scale_jitter, 1.0 + scale_jitter)
    return CropBox(center=(box.center[0] + du, box.center[1] + dv), size=box.size * factor)


def warp_crop(
    image: np.ndarray,
    box: CropBox,
    output_size: int,
    nearest: bool,
    source_box: CropBox | None = None,
) -> np.ndarray:
    """Crop ``box`` out of ``image`` and resize it to ``output_size`` x ``output_size``.

    Pixels of the crop outside the image are 0.

    Args:
        image: (H, W) or (H, W, C) array of a dtype cv2 resamples (uint8, uint16, float32,
            float64; cast bool and int masks first): the full image, or the crop of
            ``source_box`` when that is given.
        box: the crop box, in the full image.
        output_size: side of the result, pixels.
        nearest: nearest-neighbour sampling (labels) instead of bilinear (colour).
        source_box: the box ``image`` was cropped to (a square image), or None when ``image``
            is the full image.

    Returns:
        the crop, (output_size, output_size) or (output_size, output_size, C), same dtype.
    """
    if image.ndim not in (2, 3):
        raise ValueError(f"image: expected shape (H, W) or (H, W, C), got {image.shape}")
    if output_size < 1:
        raise ValueError(f"output_size: expected a positive size, got {output_size}")
    matrix = box.transform(output_size)
    if source_box is not None:
        if image.shape[0] != image.shape[1]:
            raise ValueError(f"image: a crop of source_box must be square, got shape {image.shape}")
        # The region's map is a scale s and a shift c: its inverse is 1 / s and -c / s (a
        # general 3x3 inverse would cost more than the warp).
        to_source = source_box.transform(image.shape[0])
        inverse = np.diag([1.0 / to_source[0, 0], 1.0 / to_source[1, 1], 1.0])
        inverse[:2, 2] = -to_source[:2, 2] / np.diag(to_source)[:2]
        matrix = matrix @ inverse
    flags = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
    crop = cv2.warpAffine(
        image,
        matrix[:2],
        (output_size, output_size),
        flags=flags,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )
    # cv2 drops a trailing channel axis of size 1.
    return crop.reshape(output_size, output_size, *image.shape[2:])
