"""PointPose: the translation from the centroid, equivariance, failures, the estimator, learning."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation
from torch import nn

from posenet.geometry.rotations import REPRESENTATIONS, geodesic_distance
from posenet.inference.estimator import PoseEstimator, model_kind
from posenet.metrics.pose_accuracy import PoseAccuracy
from posenet.models.losses import ROTATION_LOSSES
from posenet.models.point_pose import PointPose

L = 8


def _model(**options) -> PointPose:
    torch.manual_seed(0)
    defaults = {"widths": (16, 32), "head_hidden": (32,), "num_points": 32, "num_classes": 2}
    return PointPose(**{**defaults, **options})


def _batch(cloud: torch.Tensor, mask: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """Crops whose L x L label pixels hold the camera points ``cloud`` (B, L*L, 3)."""
    B = cloud.shape[0]
    R = torch.as_tensor(Rotation.random(B, random_state=1).as_matrix(), dtype=torch.float32)
    return {
        "points": cloud.transpose(1, 2).reshape(B, 3, L, L),
        "mask": torch.ones(B, L, L, dtype=torch.bool) if mask is None else mask,
        "R": R,
        "t": torch.tensor([[0.1, -0.05, 0.8]]).expand(B, 3).clone(),
        "class_index": torch.arange(B) % 2,
        "model_points": torch.randn(B, 20, 3) * 0.05,
        "symmetry_axis": torch.zeros(B, 3),
        "symmetry_rotations": torch.eye(3).expand(B, 1, 3, 3).clone(),
    }


def _grid(B: int = 2) -> torch.Tensor:
    """Camera points on an 8 x 8 grid, 1 cm apart, at 1 m depth, (B, 64, 3)."""
    v, u = torch.meshgrid(torch.arange(L), torch.arange(L), indexing="ij")
    cloud = torch.stack([0.01 * u, 0.01 * v, torch.ones(L, L)], dim=-1).reshape(1, -1, 3)
    return cloud.expand(B, -1, -1).clone()


class _Constant(nn.Module):
    def __init__(self, value: list[float]) -> None:
        super().__init__()
        self.value = torch.tensor(value)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.value.expand(features.shape[0], -1)


def test_translation_is_the_centroid_plus_radius_times_the_offset():
    model = _model().eval()
    model.translation_head = _Constant([1.0, -2.0, 0.5])
    cloud = _grid(1)
    _, t = model.predict(_batch(cloud))
    points = cloud[0].double().numpy()
    centroid = points.mean(axis=0)  # (0.035, 0.035, 1)
    radius = np.percentile(np.linalg.norm(points - centroid, axis=1), 90.0)
    expected = centroid + radius * np.array([1.0, -2.0, 0.5])
    np.testing.assert_allclose(t[0].double().numpy(), expected, rtol=1e-5, atol=1e-6)


def test_moving_or_scaling_the_cloud_moves_the_pose_with_it():
    # The network sees (x - centroid) / radius: a shifted cloud keeps R and shifts t by the same
    # vector; a cloud scaled about the camera centre keeps R and scales t.
    model = _model().eval()
    cloud = _grid(2) + 0.002 * torch.randn(2, L * L, 3)
    shift = torch.tensor([0.3, -0.1, 0.4])
    with torch.no_grad():
        R, t = model.predict(_batch(cloud))
        R_moved, t_moved = model.predict(_batch(cloud + shift))
        R_scaled, t_scaled = model.predict(_batch(2.0 * cloud))
    torch.testing.assert_close(R_moved, R, atol=1e-5, rtol=0)
    torch.testing.assert_close(t_moved, t + shift, atol=1e-5, rtol=0)
    torch.testing.assert_close(R_scaled, R, atol=1e-5, rtol=0)
    torch.testing.assert_close(t_scaled, 2.0 * t, atol=1e-5, rtol=0)


def test_a_crop_without_enough_points_fails_and_is_a_miss():
    model = _model(min_points=10).eval()
    mask = torch.ones(2, L, L, dtype=torch.bool)
    mask[1] = False
    mask[1, 0, :3] = True  # three points < min_points
    batch = _batch(_grid(2), mask)
    R, t = model.predict(batch)
    assert torch.isfinite(R[0]).all() and torch.isfinite(t[0]).all()
    assert torch.isnan(R[1]).all() and torch.isnan(t[1]).all()
    metric = PoseAccuracy()
    model._evaluate(batch, metric)
    assert float(metric.compute()["failure_rate"]) == pytest.approx(0.5)
    recorded = model.test_step(batch, 0)["rotation_error"]
    assert torch.isfinite(recorded).all() and float(recorded[1].detach()) == pytest.approx(math.pi)
    # The training loss leaves the failed crop out: it equals the loss of the usable one alone.
    alone = {key: value[:1] for key, value in batch.items()}
    torch.testing.assert_close(model._loss(batch)[0], model._loss(alone)[0])


def test_the_estimator_treats_it_as_a_direct_model():
    model = _model(min_points=10)
    assert model_kind(model) == "direct"
    mask = torch.ones(2, L, L, dtype=torch.bool)
    mask[1] = False
    batch = _batch(_grid(2), mask)
    crops = {
        **batch,
        "rgb": torch.zeros(2, 3, 16, 16),
        "K": torch.eye(3).expand(2, 3, 3).clone(),
        "box_center": torch.zeros(2, 2),
        "box_size": torch.ones(2),
        "extents": torch.full((2, 3), 0.1),
        "center": torch.zeros(2, 3),
    }
    estimates = PoseEstimator(model).estimate(crops)
    assert [e.success for e in estimates] == [True, False]
    R, t = model.predict(batch)
    np.testing.assert_allclose(estimates[0].t, t[0].detach().double().numpy(), rtol=1e-6)


@pytest.mark.parametrize("loss", ROTATION_LOSSES)
@pytest.mark.parametrize("representation", sorted(REPRESENTATIONS))
def test_every_representation_and_loss_trains(representation, loss):
    model = _model(rotation=representation, loss=loss).train()
    total, rot, trans = model._loss(_batch(_grid(4) + 0.002 * torch.randn(4, L * L, 3)))
    total.backward()
    assert torch.isfinite(total) and rot > 0 and trans > 0
    grads = [p.grad for p in model.parameters() if p.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)


def test_the_rotation_is_learnt_in_the_camera_frame():
    # Camera points x = R p + t of one asymmetric cloud: a few hundred Adam steps on 16 poses
    # bring the rotation error from about 2 rad to a small fraction of it.
    torch.manual_seed(0)
    p = torch.randn(L * L, 3) * torch.tensor([0.06, 0.03, 0.015])
    p[:8, 0] += 0.08  # a bump on +x: no symmetry
    model = _model(num_classes=0, rotation="rot6d", widths=(32, 64, 128), head_hidden=(64,))
    batch = _batch(torch.zeros(16, L * L, 3))
    batch["points"] = (p @ batch["R"].transpose(1, 2) + batch["t"][:, None]).transpose(1, 2)
    batch["points"] = batch["points"].reshape(16, 3, L, L)
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    for _ in range(300):
        optimizer.zero_grad()
        model._loss(batch)[0].backward()
        optimizer.step()
    model.eval()
    with torch.no_grad():
        R, t = model.predict(batch)
    assert float(geodesic_distance(R, batch["R"]).median()) < 0.5
    assert float((t - batch["t"]).norm(dim=-1).median()) < 0.03


def test_bad_options_and_missing_inputs_are_refused():
    with pytest.raises(ValueError, match="loss"):
        _model(loss="l2")
    with pytest.raises(ValueError, match="num_points"):
        _model(num_points=0)
    with pytest.raises(ValueError, match="radius_percentile"):
        _model(radius_percentile=150.0)
    with pytest.raises(ValueError, match="rotation"):
        _model(rotation="quat")
    batch = _batch(_grid(2))
    del batch["mask"]
    with pytest.raises(ValueError, match="data.crop.labels"):
        _model().predict(batch)
