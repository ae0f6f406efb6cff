"""Input normalisation of RGB crops: ImageNet mean and standard deviation.

The ImageNet statistics are what torchvision's ResNet weights expect; with random
initialisation they still centre the inputs, so every backbone sees the same normalisation.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

__all__ = ["IMAGENET_MEAN", "IMAGENET_STD", "ImageNormalization"]

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class ImageNormalization(nn.Module):
    """``(rgb - mean) / std`` per channel for RGB in [0, 1], shape (B, 3, H, W)."""

    def __init__(self) -> None:
        super().__init__()
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def forward(self, rgb: Tensor) -> Tensor:
        if rgb.dim() != 4 or rgb.shape[1] != 3:
            raise ValueError(f"rgb: expected shape (B, 3, H, W), got {tuple(rgb.shape)}")
        return (rgb - self.mean.to(rgb.dtype)) / self.std.to(rgb.dtype)
