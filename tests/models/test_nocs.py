import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation
from training_setup import overfit_losses

from posenet.data.crop_dataset import ObjectCropDataset, collate_crops
from posenet.geometry.rotations import geodesic_distance
from posenet.geometry.symmetry import Symmetry
from posenet.models.losses import symmetric_coordinate_loss, symmetric_coordinate_targets
from posenet.models.nocs import Nocs


def _batch(scenes):
    dataset = ObjectCropDataset(
        scenes, crop_size=32, label_stride=2, classes="category", model_points=32
    )
    return collate_crops([dataset[i] for i in range(len(dataset))])


def _model(**options):
    return Nocs(encoder="small", base_channels=8, levels=4, decoder_width=32, **options)


def test_defaults_are_those_of_nocs():
    model = Nocs()
    assert (
        model.hparams.num_classes == 6
        and model.hparams.coordinates == "bins"
        and model.hparams.bins == 32
    )


def test_normalisation_matches_the_model_nocs_coordinates(fake_scenes):
    model = _model()
    batch = _batch(fake_scenes)
    normalized = model.normalize(batch["coords"], batch)
    for b in range(batch["rgb"].shape[0]):
        obj_id = int(batch["obj_id"][b])
        pixels = batch["coords"][b].permute(1, 2, 0)[batch["mask"][b]].double().numpy()
        expected = fake_scenes.models[obj_id].to_nocs(pixels)
        np.testing.assert_allclose(
            normalized[b].permute(1, 2, 0)[batch["mask"][b]].numpy(), expected, atol=1e-5
        )


def test_symmetric_loss_is_blind_to_rotations_about_y():
    """NOCS: the loss of a bottle/bowl/can is the minimum over the gt rotated about y in 60 deg
    steps, so a prediction 120 deg about y from the label costs nothing; a laptop's does."""
    generator = torch.Generator().manual_seed(0)
    coords = (torch.rand(2, 3, 8, 8, generator=generator, dtype=torch.float64) - 0.5) * 0.1
    mask = torch.ones(2, 8, 8, dtype=torch.bool)
    spin = torch.as_tensor(Rotation.from_euler("y", 120, degrees=True).as_matrix())
    rotated = torch.einsum("ij,bjhw->bihw", spin, coords)
    symmetric = torch.as_tensor(Symmetry.about_axis((0.0, 1.0, 0.0)).transforms(6))
    none = torch.as_tensor(Symmetry.none().transforms(6))
    center, diagonal = (
        torch.zeros(2, 3, dtype=torch.float64),
        torch.full((2,), 0.2, dtype=torch.float64),
    )
    model = _model(coordinates="l1").double()
    batch = {"center": center, "diagonal": diagonal}
    prediction = model.normalize(rotated, batch)
    for transforms, expect_zero in ((symmetric, True), (none, False)):
        targets = model.normalize(
            symmetric_coordinate_targets(coords, transforms.expand(2, -1, 4, 4)), batch
        )
        loss = symmetric_coordinate_loss(prediction, targets, mask, "l1").item()
        assert (loss < 1e-9) == expect_zero, loss


def test_exact_predictions_fit_the_nocs_similarity(fake_scenes):
    model = _model(coordinates="l1").double()
    batch = {k: v.double() if v.is_floating_point() else v for k, v in _batch(fake_scenes).items()}
    target = model.normalize(batch["coords"], batch)
    logits = torch.where(batch["mask"], 20.0, -20.0).double()
    model.forward = lambda rgb, class_index, *depth: (logits, target)
    scale, R, t, success = model.fit_pose(batch)
    R_gt, t_gt = model.fit_target(batch)
    assert success.all()
    torch.testing.assert_close(scale, batch["diagonal"], rtol=1e-4, atol=0)
    assert geodesic_distance(R, R_gt).max().item() < 1e-3
    torch.testing.assert_close(t, t_gt, atol=1e-4, rtol=0)
    # The NOCS pose's translation is the box centre in the camera: R c + t.
    torch.testing.assert_close(
        t_gt, (batch["R"] @ batch["center"].unsqueeze(-1)).squeeze(-1) + batch["t"]
    )


def test_overfits_a_fixed_batch_with_bins(fake_scenes):
    torch.manual_seed(0)
    model = _model(bins=32)
    batch = _batch(fake_scenes)
    losses = overfit_losses(model, batch)
    assert min(losses[-10:]) < losses[0] / 5, (losses[0], losses[-10:])


def test_a_depth_input_model_needs_the_crop_points_and_uses_them(fake_scenes):
    torch.manual_seed(0)
    model = _model(inputs="rgbd", stem_stride=2, global_context=True).eval()
    batch = _batch(fake_scenes)
    with torch.no_grad():
        mask_logits, prediction = model.predict(batch)
        moved = dict(
            batch, points=batch["points"] * torch.tensor([1.0, 1.0, 1.05]).view(1, 3, 1, 1)
        )
        _, other = model.predict(moved)
    assert mask_logits.shape == batch["mask"].shape and prediction.shape[:2] == (
        batch["rgb"].shape[0],
        3,
    )
    assert not torch.allclose(prediction, other)
    with pytest.raises(ValueError, match="points"):
        model(batch["rgb"], batch["class_index"])
    loss = model.training_step(batch, 0)
    loss.backward()
    assert torch.isfinite(loss)
