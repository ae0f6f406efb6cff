"""PointNet networks (Qi et al., CVPR 2017): a shared per-point MLP and a max pool.

Each point goes through the same layers (1x1 convolutions with BatchNorm and ReLU,
``3 -> widths[0] -> ... -> widths[-1]``); the maximum over the points of every channel is the
global feature, which does not depend on the points' order. The class of the object (NOCS
category or object index) is appended to the global feature as a one-hot vector, as
:class:`~posenet.models.direct_pose.DirectPose` does with its image features, so the heads know
which shape the points come from. No input or feature transform nets (T-Nets): the pose heads
must see the rotation, not learn to undo it.

:class:`PointNetDense` is PointNet's segmentation network for per-point outputs: every point's
local feature, concatenated with the cloud's global feature and the class, goes through a second
shared MLP. The global feature comes from one set of points and the outputs can be asked for at
any other (every pixel of a crop, while the global feature comes from a sample of them).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["PointNetEncoder", "PointNetDense"]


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


def _shared_mlp(channels: int, widths: Sequence[int]) -> tuple[nn.Sequential, int]:
    layers: list[nn.Module] = []
    for width in widths:
        layers += [nn.Conv1d(channels, width, 1, bias=False), nn.BatchNorm1d(width), nn.ReLU()]
        channels = width
    return nn.Sequential(*layers), channels


class PointNetDense(nn.Module):
    """Point clouds (B, N, 3) to per-point outputs (B, out_features, Q) at query points.

    Each point (with the one-hot class) goes through ``local_widths``; the local features go
    through ``global_widths`` and a max pool over the cloud's points gives the global feature.
    The outputs at a query point come from ``[local feature, global feature, class]`` through
    ``head_widths`` and a last 1x1 layer of the object's class (each class has its own output
    weights, as :class:`~posenet.models.dense_correspondence.DenseCorrespondence`'s heads).

    Args:
        out_features: outputs per point and class.
        num_classes: classes, each with its own output layer and a one-hot input (>= 1).
        local_widths: channels of the per-point layers.
        global_widths: channels of the layers before the max pool.
        head_widths: channels of the per-point head.

    Example:
        >>> import torch
        >>> net = PointNetDense(4, num_classes=2, local_widths=(8,), global_widths=(16,),
        ...                     head_widths=(8,)).eval()
        >>> net(torch.randn(3, 50, 3), torch.tensor([0, 1, 1]), torch.randn(3, 70, 3)).shape
        torch.Size([3, 4, 70])
    """

    def __init__(
        self,
        out_features: int,
        num_classes: int,
        local_widths: Sequence[int] = (64, 128),
        global_widths: Sequence[int] = (256,),
        head_widths: Sequence[int] = (128, 64),
    ) -> None:
        super().__init__()
        for name, widths, empty_ok in (
            ("local_widths", local_widths, False),
            ("global_widths", global_widths, False),
            ("head_widths", head_widths, True),
        ):
            if (not widths and not empty_ok) or any(int(w) < 1 for w in widths):
                allowed = "" if empty_ok else "a non-empty list of "
                raise ValueError(f"{name}: expected {allowed}positive widths, got {list(widths)}")
        for name, value in (("num_classes", num_classes), ("out_features", out_features)):
            if value < 1:
                raise ValueError(f"{name}: expected >= 1, got {value}")
        self.num_classes = int(num_classes)
        self.out_features = int(out_features)
        self.local, local = _shared_mlp(3 + self.num_classes, [int(w) for w in local_widths])
        self.pool, pooled = _shared_mlp(local, [int(w) for w in global_widths])
        self.head, width = _shared_mlp(
            local + pooled + self.num_classes, [int(w) for w in head_widths]
        )
        self.class_weight = nn.Parameter(torch.empty(self.num_classes, self.out_features, width))
        self.class_bias = nn.Parameter(torch.zeros(self.num_classes, self.out_features))
        nn.init.kaiming_uniform_(self.class_weight.view(-1, width), a=5**0.5)

    def _local(self, points: Tensor, one_hot: Tensor) -> Tensor:
        inputs = torch.cat([points.transpose(1, 2), one_hot.expand(-1, -1, points.shape[1])], 1)
        return self.local(inputs)

    def forward(self, points: Tensor, class_index: Tensor, query: Tensor | None = None) -> Tensor:
        """Per-point outputs of the class of each cloud.

        Args:
            points: the clouds whose global feature is taken, (B, N, 3).
            class_index: class of each cloud, (B,) int64 in [0, num_classes).
            query: the points to give outputs at, (B, Q, 3); None: ``points``.

        Returns:
            the outputs, (B, out_features, Q).
        """
        if points.dim() != 3 or points.shape[-1] != 3:
            raise ValueError(f"points: expected shape (B, N, 3), got {tuple(points.shape)}")
        if class_index.shape != points.shape[:1]:
            raise ValueError(
                f"class_index: expected shape ({points.shape[0]},), got {tuple(class_index.shape)}"
            )
        if query is not None and (query.dim() != 3 or query.shape[::2] != points.shape[::2]):
            raise ValueError(
                f"query: expected shape ({points.shape[0]}, Q, 3), got {tuple(query.shape)}"
            )
        one_hot = F.one_hot(class_index.long(), self.num_classes).to(points)[..., None]
        local = self._local(points, one_hot)
        pooled = self.pool(local).amax(dim=-1, keepdim=True)
        if query is not None:
            local = self._local(query, one_hot)
        count = local.shape[-1]
        cloud_wide = torch.cat([pooled, one_hot], 1)  # (B, C, 1): the same for every point
        if len(self.head) == 0:
            features = torch.cat([local, cloud_wide.expand(-1, -1, count)], 1)
        else:
            # The first head layer on [local, global, class] is W_local local + W_cloud cloud:
            # the cloud's term once per cloud, not once per point (a third of the work).
            weight = self.head[0].weight[..., 0]
            split = local.shape[1]
            features = F.conv1d(local, weight[:, :split, None]) + weight[:, split:] @ cloud_wide
            features = self.head[1:](features)
        weight, bias = self.class_weight[class_index], self.class_bias[class_index]
        return torch.einsum("bof,bfq->boq", weight, features) + bias[..., None]
