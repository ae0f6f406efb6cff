import pytest
import torch
from torchvision.models import resnet18

from posenet.models.backbones import EncoderDecoder, ResNetEncoder, SmallEncoder, UNetDecoder, build_encoder


@pytest.mark.parametrize("name", ["resnet18", "resnet34", "small"])
def test_encoder_pyramid_shapes(name):
    encoder = build_encoder(name, base_channels=8)
    features = encoder(torch.zeros(2, 3, 64, 64))
    assert len(features) == len(encoder.channels) == len(encoder.strides)
    for feature, channels, stride in zip(features, encoder.channels, encoder.strides):
        assert feature.shape == (2, channels, 64 // stride, 64 // stride)


@pytest.mark.parametrize("encoder, stride", [("small", 1), ("small", 2), ("small", 4), ("resnet18", 4), ("resnet18", 2)])
def test_encoder_decoder_predicts_at_the_output_stride(encoder, stride):
    network = EncoderDecoder(encoder, output_stride=stride, base_channels=8, levels=4, decoder_width=32)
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
