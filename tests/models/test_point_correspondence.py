"""PointNocs and PointCoords: outputs on the label grid, invariances, the fit, learning, eval."""

from __future__ import annotations

import pytest
import torch
from scipy.spatial.transform import Rotation
from training_setup import overfit_losses

from posenet.data.crop_dataset import ObjectCropDataset, collate_crops
from posenet.geometry.rotations import geodesic_distance
from posenet.inference.estimator import PoseEstimator, model_kind
from posenet.models.point_correspondence import PointCoords, PointNocs
from posenet.models.point_encoder import PointNetDense

L = 8


def _model(cls=PointNocs, **options):
    torch.manual_seed(0)
    defaults = {
        "local_widths": (16, 32),
        "global_widths": (32,),
        "head_widths": (32,),
        "num_points": 32,
        "num_classes": 2,
    }
    return cls(**{**defaults, **options})


def _batch(B: int = 4, seed: int = 0) -> dict[str, torch.Tensor]:
    """Crops of one asymmetric object (an L-shaped set of surface points) under random poses:
    its L x L label pixels hold object points ``coords`` and camera points ``R coords + t``."""
    generator = torch.Generator().manual_seed(seed)
    u = torch.rand(B, L * L, 2, generator=generator)
    # Points on two faces of unequal size: a 10 x 6 cm face (z = 0) and a 10 x 3 cm face.
    first = torch.stack(
        [0.1 * u[..., 0] - 0.05, 0.06 * u[..., 1] - 0.03, torch.zeros_like(u[..., 0])], -1
    )
    second = torch.stack(
        [0.1 * u[..., 0] - 0.05, torch.full_like(u[..., 0], 0.03), 0.03 * u[..., 1]], -1
    )
    coords = torch.where(torch.arange(L * L)[None, :, None] % 3 == 0, second, first)
    R = torch.as_tensor(Rotation.random(B, random_state=seed).as_matrix(), dtype=torch.float32)
    t = torch.tensor([0.05, -0.02, 0.7]) + 0.05 * torch.randn(B, 3, generator=generator)
    points = coords @ R.transpose(1, 2) + t[:, None]
    extents = torch.tensor([0.1, 0.06, 0.03])

    def grid(x: torch.Tensor) -> torch.Tensor:
        return x.transpose(1, 2).reshape(B, 3, L, L)

    return {
        "points": grid(points),
        "coords": grid(coords),
        "mask": torch.ones(B, L, L, dtype=torch.bool),
        "R": R,
        "t": t,
        "class_index": torch.zeros(B, dtype=torch.long),
        "center": torch.tensor([0.0, 0.0, 0.015]).expand(B, 3).clone(),
        "extents": extents.expand(B, 3).clone(),
        "diagonal": extents.norm().expand(B).clone(),
        "symmetry_transforms": torch.eye(4).expand(B, 1, 4, 4).clone(),
        "symmetry_axis": torch.zeros(B, 3),
        "symmetry_rotations": torch.eye(3).expand(B, 1, 3, 3).clone(),
    }


def test_training_outputs_are_written_at_the_sampled_pixels_only():
    model = _model().train()
    batch = _batch()
    batch["mask"][:, : L // 2] = False  # half the crop is off the object
    mask_logits, prediction = model.predict(batch)
    observed = mask_logits > 0
    assert torch.all(mask_logits.abs() == 20.0)
    # 32 distinct pixels of the 32 on the mask: every one, and none off it.
    assert torch.equal(observed, batch["mask"])
    assert prediction.shape == (4, 3, 32, L, L)  # 32 bins per axis
    assert torch.all(prediction[~observed[:, None, None].expand_as(prediction)] == 0)


def test_evaluation_outputs_cover_every_valid_pixel_and_repeat():
    model = _model(num_points=8).eval()
    batch = _batch()
    batch["points"][0, 2, 0, 0] = 0.0  # a pixel without depth
    with torch.no_grad():
        mask_logits, prediction = model.predict(batch)
        again = model.predict(batch)[1]
    expected = batch["mask"].clone()
    expected[0, 0, 0] = False
    # The global feature comes from 8 points, the outputs are at all 63 or 64 valid pixels.
    assert torch.equal(mask_logits > 0, expected)
    torch.testing.assert_close(prediction, again, rtol=0, atol=0)


def test_outputs_do_not_change_when_the_cloud_is_moved_or_scaled():
    # The network sees (x - centroid) / radius: the object twice as far (the cloud scaled about
    # the camera centre) or shifted gives the same coordinates, so the fit follows the cloud.
    model = _model(coordinates="l1").eval()
    batch = _batch()
    moved = {
        **batch,
        "points": 2.0 * batch["points"] + torch.tensor([0.1, 0.0, 0.3])[:, None, None],
    }
    with torch.no_grad():
        prediction = model.predict(batch)[1]
        moved_prediction = model.predict(moved)[1]
    torch.testing.assert_close(moved_prediction, prediction, rtol=1e-4, atol=1e-5)


def test_a_crop_with_too_few_points_has_no_outputs_and_fails_its_fit():
    model = _model(min_points=16).eval()
    batch = _batch(2)
    batch["mask"][1] = False
    batch["mask"][1, 0, :5] = True  # 5 points
    with torch.no_grad():
        mask_logits, _ = model.predict(batch)
        _, R, _, success = model.fit_pose(batch)
    assert (mask_logits[0] > 0).all() and not (mask_logits[1] > 0).any()
    assert not success[1] and torch.isnan(R[1]).all()


def test_the_network_outputs_depend_on_the_class():
    net = PointNetDense(3, num_classes=2, local_widths=(8,), global_widths=(8,), head_widths=(8,))
    points = torch.randn(2, 20, 3)
    out = net.eval()(points, torch.tensor([0, 1]))
    same = net(points, torch.tensor([0, 0]))
    torch.testing.assert_close(out[0], same[0])
    assert not torch.allclose(out[1], same[1])
    with pytest.raises(ValueError, match="class_index"):
        net(points, torch.tensor([0]))
    with pytest.raises(ValueError, match="query"):
        net(points, torch.tensor([0, 1]), torch.randn(3, 5, 3))


@pytest.mark.parametrize("cls", [PointNocs, PointCoords])
def test_learns_the_coordinates_of_a_fixed_batch_and_fits_its_poses(cls):
    # Learning through the sampled-pixel layout: were the outputs written at other pixels than
    # the points they came from, the fitted rotations would not approach the truth.
    model = _model(cls, coordinates="l1", num_points=64)
    batch = _batch(4)
    losses = overfit_losses(model, batch, steps=300, lr=3e-3)
    assert min(losses[-10:]) < losses[0] / 10, (losses[0], losses[-10:])
    model.eval()
    with torch.no_grad():
        scale, R, t, success = model.fit_pose(batch)
    R_gt, t_gt = model.fit_target(batch)
    assert success.all()
    assert torch.rad2deg(geodesic_distance(R, R_gt)).max() < 10.0
    assert (t - t_gt).norm(dim=-1).max() < 0.01
    if cls is PointNocs:
        torch.testing.assert_close(scale, batch["diagonal"], rtol=0.1, atol=0)


def test_a_crop_gives_the_same_outputs_in_any_batch():
    # Evaluation draws every crop's sample from the same numbers: reordering the batch, or
    # evaluating a crop alone, reorders the outputs and changes nothing else.
    model = _model(num_points=16).eval()
    batch = _batch(3)
    batch["mask"][1, :3] = False  # crops with different valid pixels
    order = torch.tensor([2, 0, 1])
    reordered = {key: value[order] for key, value in batch.items()}
    alone = {key: value[1:2] for key, value in batch.items()}
    with torch.no_grad():
        prediction = model.predict(batch)[1]
        torch.testing.assert_close(model.predict(reordered)[1], prediction[order])
        torch.testing.assert_close(model.predict(alone)[1], prediction[1:2])


def test_options_are_refused_by_name():
    assert model_kind(_model(PointNocs)) == "nocs" and model_kind(_model(PointCoords)) == "coords"
    assert PointNocs.crop_inputs == ("points", "mask")
    with pytest.raises(ValueError, match="num_points"):
        PointNocs(num_points=0)
    with pytest.raises(ValueError, match="coordinates"):
        PointNocs(coordinates="l2")
    with pytest.raises(ValueError, match="global_widths"):
        PointNetDense(3, num_classes=1, global_widths=())
    # Its mask is the crop's: a threshold on it is refused, and none is recorded.
    with pytest.raises(ValueError, match="mask_threshold"):
        PoseEstimator(_model(PointNocs), mask_threshold=0.9)
    assert PoseEstimator(_model(PointNocs)).settings()["mask_threshold"] is None


def test_a_batch_without_a_usable_crop_still_reaches_every_parameter():
    # Every process of a DDP run must take part in the gradient reduction.
    model = _model().train()
    batch = _batch(2)
    batch["mask"][:] = False
    (loss,) = model._loss(batch)
    loss.backward()
    assert loss.item() == 0.0
    assert all(p.grad is not None for p in model.parameters() if p.requires_grad)


def test_trains_on_real_crops_and_the_estimator_fits_them(fake_scenes):
    dataset = ObjectCropDataset(
        fake_scenes, crop_size=32, label_stride=2, classes="category", model_points=32
    )
    batch = collate_crops([dataset[i] for i in range(len(dataset))])
    model = _model(PointNocs, num_classes=6)
    losses = overfit_losses(model, batch, steps=40)
    assert min(losses[-5:]) < losses[0], (losses[0], losses[-5:])
    # The estimator with the model's mask convention: given exact coordinates at the pixels
    # the point model has outputs for, it recovers the true poses from the image's depth.
    item = fake_scenes[0]
    crops = collate_crops(dataset.scene_crops(item))
    exact_model = _model(PointNocs, num_classes=6, coordinates="l1").eval()
    predict = exact_model.predict

    def exact(batch):
        mask_logits, _ = predict(batch)
        return mask_logits, exact_model.normalize(batch["coords"], batch).clamp(0.0, 1.0)

    exact_model.predict = exact
    estimates = PoseEstimator(exact_model).estimate(crops, depth=item["depth"])
    R_gt, t_gt = exact_model.fit_target(crops)
    assert len(estimates) == crops["R"].shape[0] and all(e.success for e in estimates)
    # Near the truth, not at it: the estimator back-projects the image's depth at the label
    # pixels' centres where the labels come from the crop's resampled points (a few degrees
    # here); pixels off the object would give no pose near the truth at all.
    for estimate, R_b, t_b in zip(estimates, R_gt, t_gt, strict=True):
        assert float(geodesic_distance(torch.as_tensor(estimate.R).float(), R_b)) < 0.15
        assert float((torch.as_tensor(estimate.t).float() - t_b).norm()) < 0.02


def test_the_head_equals_pointnet_segmentation_on_concatenated_features():
    # PointNet's segmentation head takes [point feature, global feature, class] per point; the
    # network applies the first layer's cloud-wide part once per cloud. Same outputs.
    torch.manual_seed(0)
    net = PointNetDense(6, num_classes=3, local_widths=(8, 16), global_widths=(32,)).eval()
    points, query = torch.randn(2, 40, 3), torch.randn(2, 25, 3)
    class_index = torch.tensor([2, 0])
    one_hot = torch.nn.functional.one_hot(class_index, 3).float()[..., None]
    pooled = net.pool(net._local(points, one_hot)).amax(dim=-1, keepdim=True)
    local = net._local(query, one_hot)
    concatenated = torch.cat([local, pooled.expand(-1, -1, 25), one_hot.expand(-1, -1, 25)], 1)
    features = net.head(concatenated)
    expected = torch.einsum("bof,bfq->boq", net.class_weight[class_index], features)
    expected = expected + net.class_bias[class_index][..., None]
    torch.testing.assert_close(net(points, class_index, query), expected, rtol=1e-5, atol=1e-6)
