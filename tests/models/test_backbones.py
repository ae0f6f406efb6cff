import pytest
import torch
from torchvision.models import resnet18

from posenet.models.backbones import (
    EncoderDecoder,
    ResNetEncoder,
    SmallEncoder,
    UNetDecoder,
    build_encoder,
)


@pytest.mark.parametrize("name", ["resnet18", "resnet34", "small"])
def test_encoder_pyramid_shapes(name):
    encoder = build_encoder(name, base_channels=8)
    features = encoder(torch.zeros(2, 3, 64, 64))
    assert len(features) == len(encoder.channels) == len(encoder.strides)
    for feature, channels, stride in zip(features, encoder.channels, encoder.strides):
        assert feature.shape == (2, channels, 64 // stride, 64 // stride)


@pytest.mark.parametrize(
    "encoder, stride", [("small", 1), ("small", 2), ("small", 4), ("resnet18", 4), ("resnet18", 2)]
)
def test_encoder_decoder_predicts_at_the_output_stride(encoder, stride):
    network = EncoderDecoder(
        encoder, output_stride=stride, base_channels=8, levels=4, decoder_width=32
    )
    out = network(torch.zeros(1, 3, 64, 48))
    assert out.shape == (1, network.out_channels, 64 // stride, 48 // stride)


def test_decoder_refuses_a_stride_the_encoder_lacks():
    with pytest.raises(ValueError, match="output_stride"):
        UNetDecoder((8, 16), (1, 2), output_stride=4)


def test_weights_are_loaded_from_a_local_file(tmp_path):
    torch.manual_seed(0)
    reference = resnet18(weights=None)
    path = tmp_path / "resnet18.pth"
    torch.save(reference.state_dict(), path)
    encoder = ResNetEncoder(18, weights_path=path)
    torch.testing.assert_close(encoder.stem[0].weight, reference.conv1.weight)
    torch.testing.assert_close(encoder.layers[3][1].conv2.weight, reference.layer4[1].conv2.weight)


def test_missing_or_corrupt_weights_name_the_path(tmp_path):
    with pytest.raises(ValueError, match="nowhere.pth"):
        build_encoder("resnet18", weights_path=tmp_path / "nowhere.pth")
    bad = tmp_path / "bad.pth"
    bad.write_bytes(b"garbage")
    with pytest.raises(ValueError, match="bad.pth"):
        build_encoder("resnet34", weights_path=bad)
    other = tmp_path / "other.pth"
    torch.save({"conv.weight": torch.zeros(1)}, other)
    with pytest.raises(ValueError, match="does not fit"):
        build_encoder("resnet18", weights_path=other)


def test_bad_names():
    with pytest.raises(ValueError, match="resnet18.*resnet34.*small"):
        build_encoder("vgg16")
    with pytest.raises(ValueError, match="weights_path"):
        build_encoder("small", weights_path="x.pth")
    with pytest.raises(ValueError, match="levels"):
        SmallEncoder(levels=1)


def test_a_stride_two_stem_halves_every_level():
    encoder = SmallEncoder(base_channels=8, levels=4, stem_stride=2)
    assert encoder.strides == (2, 4, 8, 16)
    features = encoder(torch.zeros(1, 3, 64, 64))
    assert [f.shape[-1] for f in features] == [32, 16, 8, 4]
    network = EncoderDecoder(
        "small", output_stride=2, base_channels=8, levels=4, decoder_width=16, stem_stride=2
    )
    assert network(torch.zeros(1, 3, 64, 64)).shape[-2:] == (32, 32)
    with pytest.raises(ValueError, match="stem_stride"):
        SmallEncoder(stem_stride=4)


@pytest.mark.parametrize("global_context", [False, True])
def test_global_context_lets_every_output_pixel_see_the_whole_crop(global_context):
    """A change in one corner of the input reaches the opposite corner of the output only
    through the global context (the receptive field of a 3-level pyramid is smaller)."""
    torch.manual_seed(0)
    network = (
        EncoderDecoder(
            "small",
            output_stride=1,
            base_channels=4,
            levels=3,
            decoder_width=8,
            global_context=global_context,
        )
        .double()
        .eval()
    )
    image = torch.rand(1, 3, 128, 128, dtype=torch.float64)
    changed = image.clone()
    changed[..., :32] += 5.0  # the left quarter; the right quarter is 64 px away
    with torch.no_grad():
        difference = (network(changed) - network(image))[..., -32:].abs().max()
    assert (float(difference) > 1e-12) == global_context


def test_extra_input_channels_keep_the_loaded_rgb_filters(tmp_path):
    torch.manual_seed(0)
    reference = resnet18(weights=None)
    path = tmp_path / "resnet18.pth"
    torch.save(reference.state_dict(), path)
    encoder = ResNetEncoder(18, weights_path=path, in_channels=7)
    weight = encoder.stem[0].weight
    assert weight.shape[1] == 7
    torch.testing.assert_close(weight[:, :3], reference.conv1.weight)
    assert float(weight[:, 3:].abs().max()) == 0.0
