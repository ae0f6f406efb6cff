"""Domain randomisation: tileable textures, backgrounds, user images, lights, materials."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from posenet.render.randomization import (
    BACKGROUND_KINDS,
    TEXTURE_KINDS,
    BackgroundImages,
    RandomizationConfig,
    procedural_background,
    procedural_texture,
    sample_lights,
    sample_material,
)


@pytest.mark.parametrize("kind", TEXTURE_KINDS)
def test_textures_tile_seamlessly_and_repeat_for_a_seed(kind):
    for seed in range(5):
        texture = procedural_texture(kind, np.random.default_rng(seed), size=64).astype(float)
        assert texture.shape == (64, 64, 3)
        # Across the wrap-around seam neighbouring texels differ no more than inside the tile.
        inner = max(np.abs(np.diff(texture, axis=0)).max(), np.abs(np.diff(texture, axis=1)).max())
        seam = max(
            np.abs(texture[0] - texture[-1]).max(), np.abs(texture[:, 0] - texture[:, -1]).max()
        )
        assert seam <= inner + 1e-9
        again = procedural_texture(kind, np.random.default_rng(seed), size=64)
        assert np.array_equal(again, texture.astype(np.uint8))


@pytest.mark.parametrize("kind", BACKGROUND_KINDS)
def test_backgrounds_have_the_image_size_and_vary(kind):
    a = procedural_background(kind, np.random.default_rng(0), (48, 64))
    b = procedural_background(kind, np.random.default_rng(1), (48, 64))
    assert a.shape == (48, 64, 3) and a.dtype == np.uint8
    assert not np.array_equal(a, b)
    assert np.array_equal(a, procedural_background(kind, np.random.default_rng(0), (48, 64)))


def test_unknown_kinds_are_refused_with_the_valid_ones():
    with pytest.raises(ValueError, match="stripes"):
        procedural_texture("marble", np.random.default_rng(0))
    with pytest.raises(ValueError, match="gradient"):
        procedural_background("sky", np.random.default_rng(0), (8, 8))
    with pytest.raises(ValueError, match="light_kinds"):
        RandomizationConfig(light_kinds=["area"])


def test_background_folder_errors_name_the_folder(tmp_path):
    with pytest.raises(ValueError, match="not a directory"):
        BackgroundImages(tmp_path / "missing")
    (tmp_path / "notes.txt").write_text("no images here")
    with pytest.raises(ValueError, match=str(tmp_path)):
        BackgroundImages(tmp_path)


def test_background_images_are_cropped_and_resized(tmp_path):
    image = np.zeros((100, 300, 3), np.uint8)
    image[:, :150] = (0, 0, 255)  # red left half (OpenCV's BGR order on disk)
    image[:, 150:] = (0, 255, 0)  # green right half
    cv2.imwrite(str(tmp_path / "photo.png"), image)
    backgrounds = BackgroundImages(tmp_path)
    for seed in range(5):
        crop = backgrounds.sample(np.random.default_rng(seed), (48, 64)).astype(int)
        assert crop.shape == (48, 64, 3)
        # Returned as RGB: red and green mix, the blue channel stays empty.
        assert crop[..., 2].max() == 0
        assert np.all(np.abs(crop[..., 0] + crop[..., 1] - 255) <= 1)


def test_lights_come_from_above_and_share_the_illuminance():
    config = RandomizationConfig(light_count=(1, 4), light_intensity=(2.0, 2.0))
    up = np.array([0.0, -1.0, 0.0])
    target = np.array([0.0, 0.0, 1.0])
    for seed in range(20):
        lights = sample_lights(config, np.random.default_rng(seed), target, up)
        assert 1 <= len(lights) <= 4
        for light in lights:
            if light.kind == "directional":
                assert light.direction @ up < 0  # travelling downward
                assert light.intensity == pytest.approx(2.0 / len(lights))
            else:
                distance = np.linalg.norm(light.position - target)
                assert (light.position - target) @ up > 0
                assert light.intensity / distance**2 == pytest.approx(2.0 / len(lights))


def test_materials_respect_ranges_and_tables_are_always_textured():
    config = RandomizationConfig(metallic=(0.2, 0.3), roughness=(0.5, 0.6), texture_probability=0.0)
    for seed in range(10):
        material = sample_material(config, np.random.default_rng(seed))
        assert 0.2 <= material.metallic <= 0.3 and 0.5 <= material.roughness <= 0.6
        assert material.texture is None
        table = sample_material(config, np.random.default_rng(seed), table=True)
        assert table.texture is not None
        assert 1 / 0.8 <= table.texture_scale <= 1 / 0.15
