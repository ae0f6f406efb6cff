import pytest
import torch
from torchvision.transforms.v2 import functional as F

from posenet.data.augmentation import ColorAugmentation


def _image() -> torch.Tensor:
    return torch.rand(3, 24, 24, generator=torch.Generator().manual_seed(0))


def test_same_seed_same_result_and_the_global_stream_is_untouched():
    augment = ColorAugmentation(hue=0.1, blur_probability=1.0, noise_probability=1.0)
    torch.manual_seed(123)
    expected_next = torch.rand(1)
    torch.manual_seed(123)
    first = augment(_image(), seed=5)
    assert torch.rand(1).item() == expected_next.item()
    torch.testing.assert_close(first, augment(_image(), seed=5))
    assert not torch.equal(first, augment(_image(), seed=6))
    assert first.shape == (3, 24, 24) and 0.0 <= first.min() and first.max() <= 1.0


def test_identity_settings_leave_the_image_unchanged():
    augment = ColorAugmentation(
        brightness=0, contrast=0, saturation=0, hue=0, blur_probability=0, noise_probability=0
    )
    torch.testing.assert_close(augment(_image(), seed=1), _image())


def test_brightness_only_is_torchvisions_adjustment_with_a_factor_in_range():
    image = _image() * 0.5  # no clipping at the top
    augment = ColorAugmentation(
        brightness=0.3, contrast=0, saturation=0, blur_probability=0, noise_probability=0
    )
    factors = []
    for seed in range(50):
        out = augment(image, seed)
        factor = (out.sum() / image.sum()).item()
        torch.testing.assert_close(out, F.adjust_brightness(image, factor), atol=1e-5, rtol=0)
        factors.append(factor)
    assert 0.7 <= min(factors) < 0.8 and 1.2 < max(factors) <= 1.3


def test_noise_has_the_configured_spread():
    image = torch.full((3, 64, 64), 0.5)
    augment = ColorAugmentation(
        brightness=0,
        contrast=0,
        saturation=0,
        blur_probability=0,
        noise_probability=1.0,
        noise_sigma=0.05,
    )
    assert (augment(image, 3) - image).std().item() == pytest.approx(0.05, rel=0.1)


def test_bad_options_and_inputs():
    with pytest.raises(ValueError, match="blur_probability"):
        ColorAugmentation(blur_probability=1.5)
    with pytest.raises(ValueError, match="hue"):
        ColorAugmentation(hue=0.7)
    with pytest.raises(ValueError, match="brightness"):
        ColorAugmentation(brightness=1.0)
    with pytest.raises(ValueError, match="blur_sigma"):
        ColorAugmentation(blur_sigma=(0.0, 1.0))
    with pytest.raises(ValueError, match="image"):
        ColorAugmentation()(torch.zeros(1, 8, 8), seed=0)
