"""Image backbones: torchvision ResNets and a small CPU-friendly encoder, with a U-Net decoder.

An encoder returns a pyramid of feature maps (finest first) and states their channels and
strides; :class:`UNetDecoder` climbs that pyramid back with skip connections up to a chosen
output stride, as GDR-Net predicts 64x64 maps from 256x256 crops (stride 4). Dense heads that
stop at a reduced resolution are what make CPU training of dense models practical.

Names accepted by :func:`build_encoder`: ``resnet18``, ``resnet34`` (torchvision, random
initialisation unless ``weights_path`` names a local state_dict file: nothing is downloaded) and
``small`` (:class:`SmallEncoder`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import torch
from torch import Tensor, nn

__all__ = [
    "ENCODERS",
    "ResNetEncoder",
    "SmallEncoder",
    "UNetDecoder",
    "EncoderDecoder",
    "build_encoder",
]

ENCODERS = ("resnet18", "resnet34", "small")


def _load_state_dict(module: nn.Module, weights_path: str | os.PathLike) -> None:
    path = Path(weights_path)
    if not path.is_file():
        raise ValueError(f"weights_path: no weights file at {path}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # noqa: BLE001 - any unpickling failure means a corrupt file
        raise ValueError(f"weights_path: cannot read a state_dict from {path}: {error}") from error
    if isinstance(state, dict) and "state_dict" in state:
        state = state["state_dict"]
    if not isinstance(state, dict):
        raise ValueError(
            f"weights_path: expected a state_dict in {path}, got {type(state).__name__}"
        )
    # The classifier is dropped from the encoder: its weights are neither needed nor required.
    state = {k: v for k, v in state.items() if not k.startswith("fc.")}
    missing, unexpected = module.load_state_dict(state, strict=False)
    missing = [k for k in missing if not k.startswith("fc.")]
    if missing or unexpected:
        raise ValueError(
            f"weights_path: {path} does not fit the network: missing keys {missing[:5]}, "
            f"unexpected keys {unexpected[:5]}"
        )


class ResNetEncoder(nn.Module):
    """A torchvision ResNet-18/34 without its classifier, returning five feature maps.

    Args:
        depth: 18 or 34.
        weights_path: a local file holding a torchvision ResNet state_dict (for example
            ImageNet weights saved with ``torch.save(resnet18(weights=...).state_dict(), path)``);
            None for random initialisation. Nothing is downloaded.
        in_channels: input channels (3 for RGB); other values replace the first convolution.

    Attributes:
        channels: channels of the five maps, (64, 64, 128, 256, 512).
        strides: their strides, (2, 4, 8, 16, 32).
    """

    def __init__(
        self, depth: int = 18, weights_path: str | os.PathLike | None = None, in_channels: int = 3
    ) -> None:
        super().__init__()
        from torchvision.models import resnet18, resnet34

        builders = {18: resnet18, 34: resnet34}
        if depth not in builders:
            raise ValueError(f"depth: expected one of {sorted(builders)}, got {depth}")
        network = builders[depth](weights=None)
        if weights_path is not None:
            _load_state_dict(network, weights_path)
        if in_channels != 3:
            rgb_weight = network.conv1.weight.detach()
            network.conv1 = nn.Conv2d(
                in_channels, 64, kernel_size=7, stride=2, padding=3, bias=False
            )
            if weights_path is not None and in_channels > 3:
                # Loaded RGB filters stay; the extra input channels start at zero, so the
                # network starts as the pretrained one and learns to use them.
                with torch.no_grad():
                    network.conv1.weight.zero_()
                    network.conv1.weight[:, :3] = rgb_weight
        self.stem = nn.Sequential(network.conv1, network.bn1, network.relu)
        self.pool = network.maxpool
        self.layers = nn.ModuleList(
            [network.layer1, network.layer2, network.layer3, network.layer4]
        )
        self.channels = (64, 64, 128, 256, 512)
        self.strides = (2, 4, 8, 16, 32)

    def forward(self, image: Tensor) -> list[Tensor]:
        """Feature maps, finest first: shapes (B, C_k, H / s_k, W / s_k) for ``(C_k, s_k)``."""
        features = [self.stem(image)]
        x = self.pool(features[0])
        for layer in self.layers:
            x = layer(x)
            features.append(x)
        return features


def _conv_block(in_channels: int, out_channels: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(in_channels, out_channels, 3, stride=stride, padding=1, bias=False),
        nn.BatchNorm2d(out_channels),
        nn.ReLU(inplace=True),
        nn.Conv2d(out_channels, out_channels, 3, padding=1, bias=False),
        nn.BatchNorm2d(out_channels),
        nn.ReLU(inplace=True),
    )


class SmallEncoder(nn.Module):
    """A small convolutional encoder for CPU training (a U-Net encoder).

    Level 0 has ``base_channels`` at the input resolution (``stem_stride`` 1) or at half of it
    (``stem_stride`` 2); each further level halves the resolution with a strided convolution and
    doubles the channels. A stride-2 stem suits dense heads that stop at stride 2: the
    full-resolution level would cost a third of the step and feed no output.

    Args:
        base_channels: channels of level 0.
        levels: number of levels (the coarsest stride is ``stem_stride * 2 ** (levels - 1)``).
        in_channels: input channels.
        stem_stride: stride of level 0, 1 or 2.

    Attributes:
        channels: ``base_channels * 2 ** k`` per level k.
        strides: ``stem_stride * 2 ** k`` per level k.
    """

    def __init__(
        self, base_channels: int = 16, levels: int = 5, in_channels: int = 3, stem_stride: int = 1
    ) -> None:
        super().__init__()
        if base_channels < 1 or levels < 2:
            raise ValueError(
                f"base_channels, levels: expected >= 1 and >= 2, got {base_channels} and {levels}"
            )
        if stem_stride not in (1, 2):
            raise ValueError(f"stem_stride: expected 1 or 2, got {stem_stride}")
        self.channels = tuple(base_channels * 2**k for k in range(levels))
        self.strides = tuple(stem_stride * 2**k for k in range(levels))
        blocks = [_conv_block(in_channels, self.channels[0], stride=stem_stride)]
        blocks += [
            _conv_block(self.channels[k - 1], self.channels[k], stride=2) for k in range(1, levels)
        ]
        self.blocks = nn.ModuleList(blocks)

    def forward(self, image: Tensor) -> list[Tensor]:
        """Feature maps, finest first: shapes (B, C_k, H / 2^k, W / 2^k)."""
        features = []
        x = image
        for block in self.blocks:
            x = block(x)
            features.append(x)
        return features


def build_encoder(
    name: str = "resnet18",
    weights_path: str | os.PathLike | None = None,
    base_channels: int = 16,
    levels: int = 5,
    in_channels: int = 3,
    stem_stride: int = 1,
) -> ResNetEncoder | SmallEncoder:
    """An encoder by name (one of :data:`ENCODERS`).

    Args:
        name: "resnet18", "resnet34" or "small".
        weights_path: local ResNet state_dict (ResNets only).
        base_channels: channels of the small encoder's first level.
        levels: levels of the small encoder.
        in_channels: input channels.
        stem_stride: stride of the small encoder's first level (the ResNets' is 2).
    """
    if name in ("resnet18", "resnet34"):
        return ResNetEncoder(
            int(name[len("resnet") :]), weights_path=weights_path, in_channels=in_channels
        )
    if name == "small":
        if weights_path is not None:
            raise ValueError(
                "weights_path: only the ResNet encoders load weights, got one for 'small'"
            )
        return SmallEncoder(
            base_channels=base_channels,
            levels=levels,
            in_channels=in_channels,
            stem_stride=stem_stride,
        )
    raise ValueError(f"encoder: unknown name {name!r}; expected one of {list(ENCODERS)}")


class UNetDecoder(nn.Module):
    """Upsample the coarsest map of an encoder pyramid to ``output_stride`` with skips.

    Each step doubles the resolution (bilinear), concatenates the encoder map of that stride and
    applies two 3x3 convolutions.

    Args:
        channels: encoder channels per level, finest first.
        strides: encoder strides per level, finest first (powers of two).
        output_stride: stride of the output map; must be one of ``strides``.
        width: channels of the coarsest decoder step; each finer step halves them, down to
            ``min_width``.
        min_width: lower bound of the decoder's channels.
        global_context: append the spatial mean of the coarsest map to each of its pixels, so
            that every output pixel sees the whole crop: which side of an object a pixel lies on
            (the handle of a mug, the lid of a laptop) is not a local property.

    Attributes:
        out_channels: channels of the output map.
    """

    def __init__(
        self,
        channels: Sequence[int],
        strides: Sequence[int],
        output_stride: int = 2,
        width: int = 128,
        min_width: int = 32,
        global_context: bool = False,
    ) -> None:
        super().__init__()
        if output_stride not in strides:
            raise ValueError(
                f"output_stride: expected one of the encoder strides {list(strides)}, "
                f"got {output_stride}"
            )
        self.output_stride = output_stride
        self.global_context = bool(global_context)
        self.levels = [k for k, s in enumerate(strides) if s >= output_stride]
        blocks = []
        current = channels[-1] * (2 if self.global_context else 1)
        out = width
        for k in reversed(self.levels[:-1]):
            blocks.append(_conv_block(current + channels[k], out))
            current = out
            out = max(min_width, out // 2)
        self.blocks = nn.ModuleList(blocks)
        self.out_channels = current

    def forward(self, features: Sequence[Tensor]) -> Tensor:
        """The decoded map (B, out_channels, H / output_stride, W / output_stride)."""
        x = features[self.levels[-1]]
        if self.global_context:
            x = torch.cat([x, x.mean(dim=(-2, -1), keepdim=True).expand_as(x)], dim=1)
        for block, k in zip(self.blocks, reversed(self.levels[:-1])):
            skip = features[k]
            x = nn.functional.interpolate(
                x, size=skip.shape[-2:], mode="bilinear", align_corners=False
            )
            x = block(torch.cat([x, skip], dim=1))
        return x


class EncoderDecoder(nn.Module):
    """An encoder and a U-Net decoder: image (B, C, H, W) to features (B, F, H / s, W / s).

    Args:
        encoder: encoder name (:func:`build_encoder`).
        output_stride: stride of the output map (e.g. 2: 64 px crops give 32 px maps).
        weights_path: local ResNet weights.
        base_channels: small encoder's first-level channels.
        levels: small encoder's levels.
        decoder_width: channels of the coarsest decoder step.
        decoder_min_width: lower bound of the decoder's channels.
        in_channels: input channels (3 for RGB, more with geometric inputs).
        stem_stride: small encoder's first-level stride.
        global_context: see :class:`UNetDecoder`.
    """

    def __init__(
        self,
        encoder: str = "small",
        output_stride: int = 2,
        weights_path: str | os.PathLike | None = None,
        base_channels: int = 16,
        levels: int = 5,
        decoder_width: int = 128,
        decoder_min_width: int = 32,
        in_channels: int = 3,
        stem_stride: int = 1,
        global_context: bool = False,
    ) -> None:
        super().__init__()
        self.encoder = build_encoder(
            encoder, weights_path, base_channels, levels, in_channels, stem_stride
        )
        self.decoder = UNetDecoder(
            self.encoder.channels,
            self.encoder.strides,
            output_stride,
            decoder_width,
            decoder_min_width,
            global_context,
        )
        self.out_channels = self.decoder.out_channels
        self.output_stride = output_stride

    def forward(self, image: Tensor) -> Tensor:
        return self.decoder(self.encoder(image))
