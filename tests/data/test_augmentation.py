import pytest
import torch

from posenet.data.augmentation import ColorAugmentation


def _image() -> torch.Tensor:
    return torch.rand(3, 24, 24, generator=torch.Generator().manual_seed(0))


def test_same_seed_same_result_and_caller_stream_untouched():
    augment = ColorAugmentation(blur_probability=1.0, noise_probability=1.0)
    torch.manual_seed(123)
    expected_next = torch.rand(1)
    torch.manual_seed(123)
    first = augment(_image(), seed=5)
    assert torch.rand(1).item() == expected_next.item()
    torch.testing.assert_close(first, augment(_image(), seed=5))
    assert not torch.equal(first, augment(_image(), seed=6))
    assert first.shape == (3, 24, 24) and 0.0 <= first.min() and first.max() <= 1.0


def test_identity_settings_leave_the_image_unchanged():
    augment = ColorAugmentation(brightness=0, contrast=0, saturation=0, hue=0, blur_probability=0, noise_probability=0)
    torch.testing.assert_close(augment(_image(), seed=1), _image())


def test_bad_options_and_inputs():
    with pytest.raises(ValueError, match="blur_probability"):
        ColorAugmentation(blur_probability=1.5)
    with pytest.raises(ValueError, match="hue"):
        ColorAugmentation(hue=0.7)
    with pytest.raises(ValueError, match="image"):
        ColorAugmentation()(torch.zeros(1, 8, 8), seed=0)
