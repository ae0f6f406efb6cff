"""A rotation head: an MLP that outputs the raw vector of one rotation representation.

The head never normalises its output itself: :func:`posenet.geometry.rotations.to_matrix` maps the
raw vector to a rotation matrix (Gram-Schmidt for rot6d, SVD projection for rot9d, normalisation
for quaternions, the exponential map for axis-angle, angle composition for Euler), so that every
representation is trained through the same matrix loss and only the representation differs.
"""

from __future__ import annotations

from collections.abc import Sequence

from torch import Tensor, nn

from posenet.geometry.rotations import check_representation, to_matrix
from posenet.models.mlp import MLP

__all__ = ["RotationHead"]


class RotationHead(nn.Module):
    """MLP ``in_features -> hidden... -> D`` with LeakyReLU, D the representation's dimension.

    Args:
        in_features: size of the input feature vector.
        representation: name of the rotation representation the head outputs.
        hidden: widths of the hidden layers (empty for a single linear layer).
        negative_slope: slope of the LeakyReLU activations.

    Example:
        >>> import torch
        >>> head = RotationHead(9, "rot6d", hidden=(128, 128, 128))
        >>> head.to_matrix(head(torch.randn(2, 9))).shape
        torch.Size([2, 3, 3])
    """

    def __init__(
        self,
        in_features: int,
        representation: str,
        hidden: Sequence[int] = (128, 128, 128),
        negative_slope: float = 0.01,
    ) -> None:
        super().__init__()
        self.representation = representation
        self.dimension = check_representation(representation, "rotation")
        self.mlp = MLP(in_features, hidden, self.dimension, negative_slope)

    def forward(self, features: Tensor) -> Tensor:
        """Raw representation vectors.

        Args:
            features: input features, shape (..., in_features).

        Returns:
            raw vectors of the representation, shape (..., D).
        """
        return self.mlp(features)

    def to_matrix(self, raw: Tensor) -> Tensor:
        """Rotation matrices (..., 3, 3) of raw head outputs (..., D)."""
        return to_matrix(raw, self.representation)
