import pytest
import torch
from training_setup import overfit_losses

from posenet.data.crop_dataset import ObjectCropDataset, collate_crops
from posenet.geometry.rotations import geodesic_distance
from posenet.models.dense_coords import DenseCoords


def _batch(scenes):
    dataset = ObjectCropDataset(
        scenes, crop_size=32, label_stride=2, classes="object", model_points=32
    )
    return collate_crops([dataset[i] for i in range(len(dataset))])


def _model(**options):
    return DenseCoords(
        num_classes=2, encoder="small", base_channels=8, levels=4, decoder_width=32, **options
    )


@pytest.mark.parametrize(
    "coordinates, shape", [("l1", (6, 3, 16, 16)), ("bins", (6, 3, 10, 16, 16))]
)
def test_outputs_of_the_crop_class(fake_scenes, coordinates, shape):
    model = _model(coordinates=coordinates, bins=10)
    batch = _batch(fake_scenes)
    mask_logits, prediction = model(batch["rgb"], batch["class_index"])
    assert mask_logits.shape == (6, 16, 16)
    assert prediction.shape == shape
    decoded = model.decode_coordinates(prediction)
    assert decoded.shape == (6, 3, 16, 16) and decoded.min() >= 0 and decoded.max() <= 1


def test_class_channels_are_selected(fake_scenes):
    model = _model()
    batch = _batch(fake_scenes)
    first, _ = model(batch["rgb"][:1], torch.tensor([0]))
    second, _ = model(batch["rgb"][:1], torch.tensor([1]))
    assert not torch.allclose(first, second)
    with pytest.raises(ValueError, match="class_index"):
        model(batch["rgb"][:1], torch.tensor([2]))


def test_extent_normalisation_hand_values(fake_scenes):
    model = _model()
    batch = _batch(fake_scenes)
    center, extents = batch["center"][:1], batch["extents"][:1]
    # Pixel 0 holds the box centre, pixel 1 the box corner centre + extents / 2.
    coords = torch.stack([center[0], center[0] + extents[0] / 2], dim=-1).view(1, 3, 1, 2)
    values = model.normalize(coords, {"center": center, "extents": extents})
    torch.testing.assert_close(values[0, :, 0, 0], torch.full((3,), 0.5))
    torch.testing.assert_close(values[0, :, 0, 1], torch.full((3,), 1.0))
    # Candidate stacks (B, M, 3, H, W) broadcast the same way.
    stacked = model.normalize(
        coords.unsqueeze(1).expand(1, 4, 3, 1, 2), {"center": center, "extents": extents}
    )
    torch.testing.assert_close(stacked[:, 2], values)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_exact_predictions_fit_the_ground_truth_pose(fake_scenes, dtype):
    model = _model().to(dtype)
    batch = {k: v.to(dtype) if v.is_floating_point() else v for k, v in _batch(fake_scenes).items()}
    target = model.normalize(batch["coords"], batch)
    logits = torch.where(batch["mask"], 20.0, -20.0).to(dtype)
    model.forward = lambda rgb, class_index, *depth: (logits, target)
    _, R, t, success = model.fit_pose(batch)
    R_gt, t_gt = model.fit_target(batch)
    assert success.all()
    assert geodesic_distance(R, R_gt).max().item() < 1e-3
    torch.testing.assert_close(t, t_gt, atol=1e-4, rtol=0)


def test_overfits_a_fixed_batch(fake_scenes):
    torch.manual_seed(0)
    model = _model()
    batch = _batch(fake_scenes)
    losses = overfit_losses(model, batch)
    assert min(losses[-10:]) < losses[0] / 5, (losses[0], losses[-10:])


def test_bad_options():
    with pytest.raises(ValueError, match="coordinates"):
        DenseCoords(num_classes=2, coordinates="l2")
    with pytest.raises(ValueError, match="num_classes"):
        DenseCoords(num_classes=0)
    with pytest.raises(ValueError, match="bins"):
        DenseCoords(num_classes=1, coordinates="bins", bins=1)
