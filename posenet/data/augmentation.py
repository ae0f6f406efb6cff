"""Colour augmentation of RGB crops with torchvision.transforms.v2, reproducible per sample.

Only the colour image is changed (brightness, contrast, saturation and hue jitter, Gaussian blur,
additive Gaussian noise), never its geometry, so every label stays valid. The parameters of each
sample are drawn from a generator seeded by the sample's seed and applied with
``torchvision.transforms.v2.functional``: the same seed gives the same augmentation whatever
process or worker runs it, and torch's global random stream is never touched.
"""

from __future__ import annotations

import torch
from torch import Tensor
from torchvision.transforms.v2 import functional as F

__all__ = ["ColorAugmentation"]


class ColorAugmentation:
    """Random colour jitter, blur and noise for float RGB images in [0, 1].

    Jitter factors are drawn uniformly: brightness, contrast and saturation in [1 - j, 1 + j]
    (as torchvision's ColorJitter), the hue shift in [-hue, hue]; they are applied in that order.

    Args:
        brightness: brightness jitter.
        contrast: contrast jitter.
        saturation: saturation jitter.
        hue: hue jitter, at most 0.5 (0 skips the RGB-HSV round trip, the costliest step).
        blur_probability: probability of a Gaussian blur (5x5 kernel).
        blur_sigma: ``(min, max)`` blur standard deviation, pixels.
        noise_probability: probability of additive Gaussian noise.
        noise_sigma: standard deviation of the noise (image range [0, 1]).
    """

    def __init__(
        self,
        brightness: float = 0.3,
        contrast: float = 0.3,
        saturation: float = 0.3,
        hue: float = 0.0,
        blur_probability: float = 0.2,
        blur_sigma: tuple[float, float] = (0.1, 1.0),
        noise_probability: float = 0.3,
        noise_sigma: float = 0.02,
    ) -> None:
        for name, p in (
            ("blur_probability", blur_probability),
            ("noise_probability", noise_probability),
        ):
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name}: expected a probability in [0, 1], got {p}")
        for name, j in (
            ("brightness", brightness),
            ("contrast", contrast),
            ("saturation", saturation),
        ):
            if not 0.0 <= j < 1.0:
                raise ValueError(f"{name}: expected a jitter in [0, 1), got {j}")
        if not 0.0 <= hue <= 0.5:
            raise ValueError(f"hue: expected 0 <= hue <= 0.5, got {hue}")
        low, high = (float(v) for v in blur_sigma)
        if not 0.0 < low <= high:
            raise ValueError(f"blur_sigma: expected 0 < min <= max, got {tuple(blur_sigma)}")
        if noise_sigma < 0:
            raise ValueError(f"noise_sigma: expected >= 0, got {noise_sigma}")
        self.brightness, self.contrast, self.saturation, self.hue = (
            brightness,
            contrast,
            saturation,
            hue,
        )
        self.blur_probability, self.blur_sigma = blur_probability, (low, high)
        self.noise_probability, self.noise_sigma = noise_probability, noise_sigma

    def __call__(self, image: Tensor, seed: int) -> Tensor:
        """The augmented image.

        Args:
            image: RGB, float in [0, 1], shape (3, H, W).
            seed: the sample's seed.

        Returns:
            the augmented image, float in [0, 1], shape (3, H, W).
        """
        if image.dim() != 3 or image.shape[0] != 3 or not image.is_floating_point():
            raise ValueError(
                "image: expected a float RGB tensor of shape (3, H, W), "
                f"got {tuple(image.shape)} {image.dtype}"
            )
        generator = torch.Generator().manual_seed(int(seed) % (2**63))
        u = torch.rand(7, generator=generator, dtype=torch.float64).tolist()

        def factor(jitter: float, draw: float) -> float:
            return 1.0 + jitter * (2.0 * draw - 1.0)

        out = F.adjust_brightness(image, factor(self.brightness, u[0]))
        out = F.adjust_contrast(out, factor(self.contrast, u[1]))
        out = F.adjust_saturation(out, factor(self.saturation, u[2]))
        if self.hue > 0:
            out = F.adjust_hue(out, self.hue * (2.0 * u[3] - 1.0))
        if u[4] < self.blur_probability:
            low, high = self.blur_sigma
            out = F.gaussian_blur(out, kernel_size=[5, 5], sigma=[low + (high - low) * u[5]])
        if u[6] < self.noise_probability and self.noise_sigma > 0:
            out = out + self.noise_sigma * torch.randn(
                out.shape, generator=generator, dtype=out.dtype
            )
        return out.clamp(0.0, 1.0)
