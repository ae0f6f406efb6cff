import pytest
import torch

from posenet.data.augmentation import ColorAugmentation
from posenet.data.crop_dataset import ObjectCropDataset, collate_crops
from posenet.geometry.camera import project_points
from posenet.models.crop_pose import site_to_translation, translation_to_site


def test_one_item_per_visible_object_with_the_documented_shapes(fake_scenes):
    dataset = ObjectCropDataset(
        fake_scenes, crop_size=32, label_stride=2, classes="object", model_points=64
    )
    assert len(dataset) == 2 * len(fake_scenes)
    item = dataset[0]
    assert item["rgb"].shape == (3, 32, 32) and item["rgb"].dtype == torch.float32
    assert 0.0 <= item["rgb"].min() and item["rgb"].max() <= 1.0
    assert item["mask"].shape == (16, 16) and item["mask"].dtype == torch.bool
    assert item["coords"].shape == item["points"].shape == (3, 16, 16)
    assert item["model_points"].shape == (64, 3)
    assert item["class_index"].item() == 0 and dataset[1]["class_index"].item() == 1
    assert item["symmetry_transforms"].shape == (1, 4, 4)
    assert dataset[1]["symmetry_transforms"].shape == (6, 4, 4)  # continuous axis, 6 steps
    torch.testing.assert_close(dataset[1]["symmetry_axis"], torch.tensor([0.0, 0.0, 1.0]))


@pytest.mark.parametrize("key", [0, (0, 11), (3, 5)])
def test_labels_are_exact_and_consistent_with_the_crop_intrinsics(fake_scenes, key):
    dataset = ObjectCropDataset(fake_scenes, crop_size=48, label_stride=2, classes="object")
    item = dataset[key]
    mask = item["mask"]
    assert mask.sum() > 20
    R, t = item["R"].double(), item["t"].double()
    coords = item["coords"].double().permute(1, 2, 0)[mask]
    points = item["points"].double().permute(1, 2, 0)[mask]
    # Camera point and object coordinate of a crop pixel come from the same source pixel.
    torch.testing.assert_close(coords @ R.T + t, points, atol=1e-5, rtol=0)
    # Each point projects with K_crop onto its own crop pixel, up to the two nearest-neighbour
    # steps: half a region pixel and half a source pixel, in crop pixels.
    rows, cols = torch.nonzero(mask, as_tuple=True)
    projected = project_points(points, item["K_crop"].double())
    index = key if isinstance(key, int) else key[0]
    region = dataset.regions[index]
    crop_pixel = item["box_size"].item() / 24  # source pixels per crop pixel
    region_pixel = region.box.size / region.mask.shape[0]
    tolerance = 0.5 * (region_pixel + 1.0) / crop_pixel + 1e-3
    assert tolerance < 0.75
    assert (projected[:, 0] - cols.double()).abs().max() <= tolerance
    assert (projected[:, 1] - rows.double()).abs().max() <= tolerance


def test_translation_targets_round_trip_through_the_item_boxes(fake_scenes):
    dataset = ObjectCropDataset(fake_scenes, crop_size=32, classes="object", labels=False)
    batch = collate_crops([dataset[(i, i)] for i in range(len(dataset))])
    site = translation_to_site(
        batch["t"].double(),
        batch["K"].double(),
        batch["box_center"].double(),
        batch["box_size"].double(),
        32,
    )
    assert site[:, :2].abs().max() < 0.5  # the object centre lies inside its jittered crop
    back = site_to_translation(
        site, batch["K"].double(), batch["box_center"].double(), batch["box_size"].double(), 32
    )
    torch.testing.assert_close(back, batch["t"].double())
    assert "mask" not in batch


def test_training_items_depend_on_the_seed_only(fake_scenes):
    dataset = ObjectCropDataset(
        fake_scenes, crop_size=32, classes="object", augmentation=ColorAugmentation()
    )
    a, b, c = dataset[(2, 99)], dataset[(2, 99)], dataset[(2, 100)]
    torch.testing.assert_close(a["rgb"], b["rgb"])
    torch.testing.assert_close(a["box_center"], b["box_center"])
    assert not torch.equal(a["rgb"], c["rgb"])
    plain = dataset[2]
    expected = 1.5 * max(dataset.regions[2].bbox[2:])
    torch.testing.assert_close(plain["box_size"], torch.tensor(expected))  # no jitter at evaluation


def test_collate_pads_symmetries_with_identities(fake_scenes):
    dataset = ObjectCropDataset(fake_scenes, crop_size=32, classes="object", labels=False)
    batch = collate_crops([dataset[0], dataset[1]])
    assert batch["symmetry_transforms"].shape == (2, 6, 4, 4)
    torch.testing.assert_close(batch["symmetry_transforms"][0], torch.eye(4).expand(6, 4, 4))
    assert batch["rgb"].shape == (2, 3, 32, 32)


def test_filters_and_bad_options(fake_scenes):
    categories = ObjectCropDataset(fake_scenes, classes="category")
    assert [categories[i]["class_index"].item() for i in (0, 1)] == [4, 3]  # laptop 5, can 4
    fake_scenes.items[0]["objects"][0]["visib_fract"] = 0.05
    assert len(ObjectCropDataset(fake_scenes, classes="object")) == 2 * len(fake_scenes) - 1
    assert len(ObjectCropDataset(fake_scenes, classes="object", min_box_size=41)) == len(
        fake_scenes
    )
    with pytest.raises(ValueError, match="classes"):
        ObjectCropDataset(fake_scenes, classes="instance")
    with pytest.raises(ValueError, match="label_stride"):
        ObjectCropDataset(fake_scenes, crop_size=30, label_stride=4)
    with pytest.raises(ValueError, match="object_ids"):
        ObjectCropDataset(fake_scenes, classes="object", object_ids=[1])[1]
    with pytest.raises(IndexError):
        categories[len(categories)]


def test_mug_without_visible_handle_is_scored_as_symmetric(fake_scenes):
    obj = fake_scenes.items[0]["objects"][0]
    obj.update(category="mug", handle_visible=False)
    item = ObjectCropDataset(fake_scenes, classes="category")[0]
    torch.testing.assert_close(item["symmetry_axis"], torch.tensor([0.0, 1.0, 0.0]))
    assert item["class_index"].item() == 5  # mug, category id 6
    # The loss is symmetric too: 6 rotations about the y axis through the origin, 60 deg apart.
    transforms = item["symmetry_transforms"].double()
    assert transforms.shape == (6, 4, 4)
    angles = sorted(
        round(float(torch.rad2deg(torch.atan2(T[0, 2], T[0, 0]))) % 360) for T in transforms
    )
    assert angles == [0, 60, 120, 180, 240, 300]
    torch.testing.assert_close(
        transforms[:, :3, 1], torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64).expand(6, 3)
    )
    assert float(transforms[:, :3, 3].abs().max()) == 0.0
    kept = ObjectCropDataset(fake_scenes, classes="category", symmetric_hidden_handle=False)[0]
    assert kept["symmetry_transforms"].shape == (1, 4, 4)
    obj.update(handle_visible=True)
    assert ObjectCropDataset(fake_scenes, classes="category")[0]["symmetry_transforms"].shape == (
        1,
        4,
        4,
    )


@pytest.mark.parametrize("key", [1, (4, 17)])
def test_uncached_items_equal_cached_ones(fake_scenes, key):
    cached = ObjectCropDataset(
        fake_scenes, crop_size=32, classes="object", augmentation=ColorAugmentation()
    )
    uncached = ObjectCropDataset(
        fake_scenes, crop_size=32, classes="object", augmentation=ColorAugmentation(), cache=False
    )
    assert uncached.index == cached.index
    a, b = cached[key], uncached[key]
    assert a.keys() == b.keys()
    for name in a:
        torch.testing.assert_close(a[name], b[name])
    with pytest.raises(ValueError, match="cache"):
        _ = uncached.regions


@pytest.mark.parametrize("cache", [True, False])
def test_depth_points_without_labels_are_those_of_the_labelled_items(fake_scenes, cache):
    """Evaluation of a depth-input model reads the crop's camera points but no labels."""
    labelled = ObjectCropDataset(
        fake_scenes, crop_size=32, label_stride=2, classes="object", cache=cache
    )
    inputs_only = ObjectCropDataset(
        fake_scenes,
        crop_size=32,
        label_stride=2,
        classes="object",
        labels=False,
        points=True,
        cache=cache,
    )
    rgb_only = ObjectCropDataset(
        fake_scenes, crop_size=32, label_stride=2, classes="object", labels=False, cache=cache
    )
    item = inputs_only[0]
    assert "mask" not in item and "coords" not in item and "points" not in rgb_only[0]
    torch.testing.assert_close(item["points"], labelled[0]["points"])
    assert float(item["points"][2].max()) > 0
