"""Colour augmentation of RGB crops with torchvision.transforms.v2, reproducible per sample.

Only the colour image is changed (jitter of brightness, contrast, saturation and hue, Gaussian
blur, additive Gaussian noise), never its geometry, so every label stays valid. Each call takes
a seed: the same seed gives the same augmentation whatever process or worker runs it.
"""

from __future__ import annotations

import torch
from torch import Tensor
from torchvision.transforms import v2

__all__ = ["ColorAugmentation"]


class ColorAugmentation:
    """Random colour jitter, blur and noise for float RGB images in [0, 1].

    Args:
        brightness: brightness jitter factor (torchvision ColorJitter).
        contrast: contrast jitter factor.
        saturation: saturation jitter factor.
        hue: hue jitter, at most 0.5.
        blur_probability: probability of a Gaussian blur.
        blur_sigma: ``(min, max)`` blur standard deviation, pixels.
        noise_probability: probability of additive Gaussian noise.
        noise_sigma: standard deviation of the noise (image range [0, 1]).
    """

    def __init__(
        self,
        brightness: float = 0.3,
        contrast: float = 0.3,
        saturation: float = 0.3,
        hue: float = 0.05,
        blur_probability: float = 0.2,
        blur_sigma: tuple[float, float] = (0.1, 1.0),
        noise_probability: float = 0.3,
        noise_sigma: float = 0.02,
    ) -> None:
        for name, p in (("blur_probability", blur_probability), ("noise_probability", noise_probability)):
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name}: expected a probability in [0, 1], got {p}")
        if not 0.0 <= hue <= 0.5:
            raise ValueError(f"hue: expected 0 <= hue <= 0.5, got {hue}")
        self.transform = v2.Compose(
            [
                v2.ColorJitter(brightness=brightness, contrast=contrast, saturation=saturation, hue=hue),
                v2.RandomApply([v2.GaussianBlur(kernel_size=5, sigma=tuple(blur_sigma))], p=blur_probability),
                v2.RandomApply([v2.GaussianNoise(sigma=noise_sigma, clip=True)], p=noise_probability),
            ]
        )

    def __call__(self, image: Tensor, seed: int) -> Tensor:
        """The augmented image.

        Args:
            image: RGB, float in [0, 1], shape (3, H, W).
            seed: the sample's seed.

        Returns:
            the augmented image, float in [0, 1], shape (3, H, W).
        """
        if image.dim() != 3 or image.shape[0] != 3 or not image.is_floating_point():
            raise ValueError(f"image: expected a float RGB tensor of shape (3, H, W), got {tuple(image.shape)} {image.dtype}")
        # torchvision draws from torch's global generator; forking it keeps the caller's stream
        # untouched and makes the result depend on the seed alone.
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(seed))
            return self.transform(image).clamp(0.0, 1.0)
