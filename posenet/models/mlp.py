"""A multilayer perceptron with LeakyReLU activations, the building block of the vector heads."""

from __future__ import annotations

from collections.abc import Sequence

from torch import nn

__all__ = ["MLP"]


class MLP(nn.Sequential):
    """``in_features -> hidden... -> out_features``: Linear layers with LeakyReLU in between.

    Args:
        in_features: input size.
        hidden: widths of the hidden layers (empty: a single linear layer).
        out_features: output size.
        negative_slope: slope of the LeakyReLU activations.
    """

    def __init__(
        self,
        in_features: int,
        hidden: Sequence[int],
        out_features: int,
        negative_slope: float = 0.01,
    ) -> None:
        if in_features < 1 or out_features < 1:
            raise ValueError(
                "in_features, out_features: expected positive sizes, "
                f"got {in_features} and {out_features}"
            )
        layers: list[nn.Module] = []
        width = int(in_features)
        for size in hidden:
            layers += [nn.Linear(width, int(size)), nn.LeakyReLU(negative_slope)]
            width = int(size)
        layers.append(nn.Linear(width, int(out_features)))
        super().__init__(*layers)
