"""A PointNet encoder (Qi et al., CVPR 2017): a shared per-point MLP and a max pool.

Each point goes through the same layers (1x1 convolutions with BatchNorm and ReLU,
``3 -> widths[0] -> ... -> widths[-1]``); the maximum over the points of every channel is the
global feature, which does not depend on the points' order. The class of the object (NOCS
category or object index) is appended to the global feature as a one-hot vector, as
:class:`~posenet.models.direct_pose.DirectPose` does with its image features, so the heads know
which shape the points come from. No input or feature transform nets (T-Nets): the pose heads
must see the rotation, not learn to undo it.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["PointNetEncoder"]


class PointNetEncoder(nn.Module):
    """Point clouds (B, N, 3) to global features (B, widths[-1] + num_classes).

    Args:
        widths: output channels of the shared MLP's layers (PointNet: 64, 128, 1024).
        num_classes: classes told apart by a one-hot vector appended to the feature (0: none).

    Example:
        >>> import torch
        >>> encoder = PointNetEncoder((16, 32), num_classes=2).eval()
        >>> encoder(torch.randn(4, 100, 3), torch.tensor([0, 1, 1, 0])).shape
        torch.Size([4, 34])
    """

    def __init__(self, widths: Sequence[int] = (64, 128, 1024), num_classes: int = 0) -> None:
        super().__init__()
        widths = [int(w) for w in widths]
        if not widths or min(widths) < 1 or num_classes < 0:
            raise ValueError(
                "widths, num_classes: expected a non-empty list of positive widths and "
                f"num_classes >= 0, got {widths} and {num_classes}"
            )
        layers: list[nn.Module] = []
        channels = 3
        for width in widths:
            layers += [nn.Conv1d(channels, width, 1, bias=False), nn.BatchNorm1d(width), nn.ReLU()]
            channels = width
        self.mlp = nn.Sequential(*layers)
        self.num_classes = int(num_classes)
        self.out_features = widths[-1] + self.num_classes

    def forward(self, points: Tensor, class_index: Tensor | None = None) -> Tensor:
        """Global features of point clouds.

        Args:
            points: centred, scaled points, (B, N, 3).
            class_index: class of each cloud, (B,) int64, needed when ``num_classes`` > 0.

        Returns:
            the features, (B, widths[-1] + num_classes).
        """
        if points.dim() != 3 or points.shape[-1] != 3:
            raise ValueError(f"points: expected shape (B, N, 3), got {tuple(points.shape)}")
        features = self.mlp(points.transpose(1, 2)).amax(dim=-1)
        if not self.num_classes:
            return features
        if class_index is None:
            raise ValueError(
                "class_index: this encoder has num_classes > 0 and needs the class of each cloud"
            )
        if class_index.shape != (points.shape[0],):
            raise ValueError(
                f"class_index: expected shape ({points.shape[0]},), got {tuple(class_index.shape)}"
            )
        one_hot = F.one_hot(class_index.long(), self.num_classes).to(features)
        return torch.cat([features, one_hot], dim=-1)
