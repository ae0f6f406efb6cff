import logging

import numpy as np
import pytest
import torch
from training_setup import smoke_generate_config

from posenet.data import SceneDataset
from posenet.data.datamodule import CropConcat, MixtureSampler, PoseDataModule


def test_mixture_sampler_follows_the_ratios_and_the_seed():
    sampler = MixtureSampler([100, 50], [3.0, 1.0], num_samples=4000, seed=0)
    indices = np.array([i for i, _ in sampler])
    share_second = np.mean(indices >= 100)
    assert share_second == pytest.approx(0.25, abs=0.03)
    assert list(sampler) == list(MixtureSampler([100, 50], [3.0, 1.0], 4000, seed=0))
    seeds = [s for _, s in sampler]
    assert len(set(seeds)) == len(seeds)
    first_epoch = list(sampler)
    sampler.set_epoch(1)
    assert list(sampler) != first_epoch


def test_mixture_sampler_sees_every_item_before_repeating():
    sampler = MixtureSampler([10], [1.0], num_samples=25, seed=3)
    indices = [i for i, _ in sampler]
    assert sorted(indices[:10]) == list(range(10)) and sorted(indices[10:20]) == list(range(10))


def test_mixture_sampler_bad_input():
    with pytest.raises(ValueError, match="ratios"):
        MixtureSampler([10, 10], [0.0, 0.0], 5)
    with pytest.raises(ValueError, match="sizes"):
        MixtureSampler([10, 0], [1.0, 1.0], 5)
    with pytest.raises(ValueError, match="ratio"):
        MixtureSampler([10], [1.0, 2.0], 5)


def test_crop_concat_forwards_int_and_seeded_keys():
    class Echo(torch.utils.data.Dataset):
        def __init__(self, name, size):
            self.name, self.size = name, size

        def __len__(self):
            return self.size

        def __getitem__(self, key):
            return self.name, key

    concat = CropConcat([Echo("a", 3), Echo("b", 2)])
    assert len(concat) == 5
    assert concat[1] == ("a", 1) and concat[3] == ("b", 0)
    assert concat[(4, 99)] == ("b", (1, 99))
    with pytest.raises(IndexError):
        concat[5]


def _module(sources, **options):
    crop = {
        "crop_size": 32,
        "label_stride": 2,
        "min_box_size": 4,
        "min_visible_fraction": 0.05,
        "model_points": 32,
    }
    return PoseDataModule(sources, crop=crop, batch_size=4, eval_batch_size=4, seed=0, **options)


@pytest.mark.xdist_group("tiny_datasets")
def test_category_level_splits_hold_out_instances(tiny_datasets):
    root = tiny_datasets["nocs"]
    module = _module(
        {"synthetic": {"root": str(root)}}, classes="category", num_classes=6, augmentation={}
    )
    module.setup("fit")
    module.setup("test")
    batch = next(iter(module.train_dataloader()))
    assert batch["rgb"].shape == (4, 3, 32, 32) and batch["mask"].shape == (4, 16, 16)
    train_objects = {
        int(o) for d in module.datasets["train"] for o in (r.target["obj_id"] for r in d.regions)
    }
    held_out = {
        int(o)
        for split in ("val", "test")
        for d in module.datasets[split]
        for o in (r.target["obj_id"] for r in d.regions)
    }
    assert train_objects and held_out and not train_objects & held_out
    val_scenes = {int(r.target["scene_id"]) for d in module.datasets["val"] for r in d.regions}
    assert val_scenes <= set(SceneDataset(root, split="val").scene_ids)
    models = SceneDataset(root).models
    assert all(models[o].split == "test" for o in held_out)


@pytest.mark.xdist_group("tiny_datasets")
def test_uncached_crops_index_native_scenes_from_their_meta(tiny_datasets):
    from posenet.data.crop_dataset import ObjectCropDataset

    scenes = SceneDataset(tiny_datasets["nocs"], split="train")
    options = {"crop_size": 32, "min_box_size": 4, "min_visible_fraction": 0.05, "model_points": 8}
    cached, uncached = (
        ObjectCropDataset(scenes, **options),
        ObjectCropDataset(scenes, cache=False, **options),
    )
    assert uncached.index == cached.index and len(cached) > 0
    torch.testing.assert_close(uncached[0]["coords"], cached[0]["coords"])


@pytest.mark.xdist_group("tiny_datasets")
def test_cotraining_draws_each_source_at_its_ratio(tiny_datasets):
    root = str(tiny_datasets["instance"])
    sources = {
        "synthetic": {"root": root, "ratio": 3.0},
        "real": {"root": root, "ratio": 1.0, "splits": {"val": None, "test": None}},
    }
    module = _module(sources, classes="object", num_classes=12, epoch_size=2000)
    module.setup("fit")
    loader = module.train_dataloader()
    sizes = [len(d) for d in module.datasets["train"]]
    indices = np.array([i for i, _ in loader.sampler])
    assert np.mean(indices >= sizes[0]) == pytest.approx(0.25, abs=0.04)
    assert len(module.datasets["val"]) == 1  # the second source has no val split


@pytest.mark.xdist_group("tiny_datasets")
def test_more_objects_than_model_classes_is_an_error(tiny_datasets):
    module = _module(
        {"synthetic": {"root": str(tiny_datasets["instance"])}}, classes="object", num_classes=3
    )
    with pytest.raises(ValueError, match="num_classes"):
        module.setup("fit")


@pytest.mark.xdist_group("tiny_datasets")
def test_prepare_data_generates_once_and_then_reuses(tmp_path, caplog):
    generate = smoke_generate_config("nocs")
    generate.num_scenes = 2
    root = tmp_path / "made"
    module = _module({"synthetic": {"root": str(root), "generate": generate}})
    with caplog.at_level(logging.INFO, logger="posenet.data.datamodule"):
        module.prepare_data()
    lines = [r.getMessage() for r in caplog.records if r.name == "posenet.data.datamodule"]
    assert (
        len(lines) == 1 and str(root) in lines[0] and "is missing, generating 2 scenes" in lines[0]
    )
    assert len(SceneDataset(root)) == 2
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="posenet.data.datamodule"):
        module.prepare_data()
    assert not [r for r in caplog.records if r.name == "posenet.data.datamodule"]
    # An interrupted generation (a scene missing) is finished, not reported as a new dataset.
    import shutil

    shutil.rmtree(root / "scenes" / "000001")
    with pytest.raises(ValueError, match="incomplete"):
        SceneDataset(root)
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="posenet.data.datamodule"):
        module.prepare_data()
    assert "is unfinished, finishing" in caplog.records[-1].getMessage()
    assert len(SceneDataset(root)) == 2


def test_a_missing_source_without_generate_names_its_path(tmp_path):
    module = _module({"real": {"root": str(tmp_path / "absent")}})
    with pytest.raises(ValueError, match=r"sources\.real\.root.*absent"):
        module.prepare_data()
    with pytest.raises(ValueError, match="root"):
        PoseDataModule({"x": {"ratio": 1.0}})
