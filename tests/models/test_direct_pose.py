import pytest
import torch
from training_setup import overfit_losses

from posenet.data.crop_dataset import ObjectCropDataset, collate_crops
from posenet.geometry.rotations import REPRESENTATIONS, from_matrix, geodesic_distance
from posenet.models.crop_pose import egocentric_to_allocentric, translation_to_site
from posenet.models.direct_pose import DirectPose


def _batch(scenes, crop_size=32, seeded=False):
    dataset = ObjectCropDataset(
        scenes, crop_size=crop_size, classes="object", labels=False, model_points=64
    )
    keys = [(i, 7 * i + 1) if seeded else i for i in range(len(dataset))]
    return collate_crops([dataset[k] for k in keys])


@pytest.mark.parametrize("representation", sorted(REPRESENTATIONS))
def test_outputs_and_poses_for_every_representation(fake_scenes, representation):
    model = DirectPose(
        rotation=representation, encoder="small", base_channels=4, num_classes=2, crop_size=32
    )
    batch = _batch(fake_scenes)
    raw, site = model(batch["rgb"], batch["class_index"])
    assert raw.shape == (6, REPRESENTATIONS[representation]) and site.shape == (6, 3)
    R, t, _, _ = model.predict_pose(batch)
    torch.testing.assert_close(
        R.transpose(1, 2) @ R, torch.eye(3).expand(6, 3, 3), atol=1e-5, rtol=0
    )
    assert t.shape == (6, 3)


@pytest.mark.parametrize("allocentric", [True, False])
def test_exact_outputs_decode_to_the_ground_truth_pose(fake_scenes, allocentric):
    """Wiring check: a network that outputs the encoded ground truth gives the ground truth."""
    model = DirectPose(
        rotation="rot6d",
        encoder="small",
        base_channels=4,
        num_classes=2,
        crop_size=32,
        allocentric=allocentric,
    ).double()
    batch = {
        k: v.double() if v.is_floating_point() else v
        for k, v in _batch(fake_scenes, seeded=True).items()
    }
    R_net = egocentric_to_allocentric(batch["R"], batch["t"]) if allocentric else batch["R"]
    site = translation_to_site(batch["t"], batch["K"], batch["box_center"], batch["box_size"], 32)
    model.forward = lambda rgb, class_index=None, *depth: (from_matrix(R_net, "rot6d"), site)
    R, t, _, _ = model.predict_pose(batch)
    torch.testing.assert_close(t, batch["t"])
    assert geodesic_distance(R, batch["R"]).max().item() < 1e-6
    total, rotation, translation = model._loss(batch)
    assert total.item() < 1e-6


def test_class_input_is_required_when_configured(fake_scenes):
    model = DirectPose(encoder="small", base_channels=4, num_classes=2, crop_size=32)
    with pytest.raises(ValueError, match="class_index"):
        model(torch.zeros(1, 3, 32, 32))
    with pytest.raises(ValueError, match="euler.*rot9d"):
        DirectPose(rotation="matrix")
    with pytest.raises(ValueError, match="point_matching"):
        DirectPose(loss="l2")
    with pytest.raises(ValueError, match="optimization"):
        DirectPose(optimization={"learning_rate": 1.0})


def test_overfits_a_fixed_batch(fake_scenes):
    torch.manual_seed(0)
    model = DirectPose(
        rotation="rot6d",
        loss="point_matching",
        encoder="small",
        base_channels=8,
        num_classes=2,
        crop_size=32,
    )
    batch = _batch(fake_scenes)
    losses = overfit_losses(model, batch)
    assert min(losses[-10:]) < losses[0] / 5, (losses[0], losses[-10:])


def test_flatten_pooling_keeps_where_a_feature_lies(fake_scenes):
    """Mean pooling cannot tell a crop from its mirror image once the features are mirrored;
    flattening the coarsest map can, and it takes only the configured crop size."""
    torch.manual_seed(0)
    batch = _batch(fake_scenes)
    for pooling, differs in (("mean", False), ("flatten", True)):
        model = (
            DirectPose(
                encoder="small", base_channels=4, num_classes=2, crop_size=32, pooling=pooling
            )
            .double()
            .eval()
        )
        # A constant-per-row input is its own mirror image in the columns: replace the encoder by
        # one whose coarsest map is mirrored between the two inputs.
        coarsest = torch.rand(6, model.encoder.channels[-1], 2, 2, dtype=torch.float64)
        outputs = []
        for features in (coarsest, coarsest.flip(-1)):
            model.encoder.forward = lambda image, features=features: [features]
            outputs.append(model(batch["rgb"].double(), batch["class_index"])[0])
        assert (not torch.allclose(outputs[0], outputs[1])) == differs
    with pytest.raises(ValueError, match="rgb"):
        DirectPose(encoder="small", base_channels=4, crop_size=32, pooling="flatten")(
            torch.rand(2, 3, 48, 48)
        )
    with pytest.raises(ValueError, match="pooling"):
        DirectPose(encoder="small", pooling="max")


def test_a_depth_input_model_trains_its_depth_filters(fake_scenes):
    torch.manual_seed(0)
    dataset = ObjectCropDataset(
        fake_scenes, crop_size=32, classes="object", labels=False, points=True, model_points=64
    )
    batch = collate_crops([dataset[i] for i in range(len(dataset))])
    model = DirectPose(
        encoder="small",
        base_channels=4,
        num_classes=2,
        crop_size=32,
        inputs="rgbd",
        pooling="flatten",
    )
    loss = model.training_step(batch, 0)
    loss.backward()
    first = model.encoder.blocks[0][0].weight
    assert first.shape[1] == 7 and float(first.grad[:, 3:].abs().sum()) > 0
    with pytest.raises(ValueError, match="points"):
        model(batch["rgb"], batch["class_index"])
