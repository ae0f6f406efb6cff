import cv2
import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from posenet.geometry.camera import DEFAULT_K
from posenet.models.crop_pose import (
    allocentric_to_egocentric,
    egocentric_to_allocentric,
    site_to_translation,
    translation_to_site,
    viewing_rotation,
)

DTYPES = [torch.float32, torch.float64]


def _translations(count: int, dtype: torch.dtype) -> torch.Tensor:
    rng = np.random.default_rng(0)
    t = np.column_stack(
        [
            rng.uniform(-0.2, 0.2, count),
            rng.uniform(-0.15, 0.15, count),
            rng.uniform(0.4, 1.2, count),
        ]
    )
    return torch.as_tensor(t, dtype=dtype)


@pytest.mark.parametrize("dtype", DTYPES)
def test_site_offset_is_the_projection_offset_in_box_units(dtype):
    t = _translations(20, dtype)
    K = torch.as_tensor(DEFAULT_K, dtype=dtype).expand(20, 3, 3)
    center = torch.full((20, 2), 300.0, dtype=dtype)
    size = torch.linspace(40.0, 200.0, 20, dtype=dtype)
    site = translation_to_site(t, K, center, size, 64)
    # Oracle: cv2.projectPoints of the object origin.
    pixels, _ = cv2.projectPoints(t.double().numpy(), np.zeros(3), np.zeros(3), DEFAULT_K, None)
    expected = (pixels.reshape(-1, 2) - 300.0) / size.double().numpy()[:, None]
    np.testing.assert_allclose(site[:, :2].double().numpy(), expected, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(
        site[:, 2].double().numpy(),
        t[:, 2].double().numpy() * size.double().numpy() / 64,
        rtol=1e-5,
    )


@pytest.mark.parametrize("dtype", DTYPES)
def test_site_round_trip(dtype):
    t = _translations(50, dtype)
    K = torch.as_tensor(DEFAULT_K, dtype=dtype)
    center = torch.as_tensor(np.random.default_rng(1).uniform(100, 500, (50, 2)), dtype=dtype)
    size = torch.full((50,), 96.0, dtype=dtype)
    back = site_to_translation(translation_to_site(t, K, center, size, 64), K, center, size, 64)
    torch.testing.assert_close(back, t, rtol=1e-5, atol=1e-6)


def test_site_depth_is_zoom_invariant():
    # Twice as far is half as large: with the crop box following the apparent size, delta_z holds.
    K = torch.as_tensor(DEFAULT_K)
    t = torch.tensor([[0.0, 0.0, 0.5], [0.0, 0.0, 1.0]], dtype=torch.float64)
    size = torch.tensor([120.0, 60.0], dtype=torch.float64)
    site = translation_to_site(
        t, K, torch.tensor([[319.5, 239.5]] * 2, dtype=torch.float64), size, 64
    )
    assert site[0, 2].item() == pytest.approx(site[1, 2].item())


def test_site_rejects_points_behind_the_camera():
    with pytest.raises(ValueError, match="t_z > 0"):
        translation_to_site(
            torch.tensor([[0.0, 0.0, -1.0]]), torch.eye(3), torch.zeros(1, 2), torch.ones(1), 64
        )


@pytest.mark.parametrize("dtype", DTYPES)
def test_viewing_rotation_is_the_shortest_arc_to_the_ray(dtype):
    t = _translations(30, dtype)
    V = viewing_rotation(t)
    direction = t / t.norm(dim=-1, keepdim=True)
    torch.testing.assert_close(V[..., 2], direction, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(
        torch.linalg.det(V), torch.ones(30, dtype=dtype), rtol=1e-5, atol=1e-5
    )
    # Oracle: the angle of the shortest arc is the angle between z and the ray, about z x ray.
    rotvec = Rotation.from_matrix(V.double().numpy()).as_rotvec()
    angle = np.arccos(direction[:, 2].double().numpy())
    np.testing.assert_allclose(np.linalg.norm(rotvec, axis=1), angle, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(rotvec[:, 2], 0.0, atol=1e-6)
    torch.testing.assert_close(
        viewing_rotation(torch.tensor([[0.0, 0.0, 2.0]], dtype=dtype))[0], torch.eye(3, dtype=dtype)
    )


def test_allocentric_round_trip_and_identity_on_the_axis():
    R = torch.as_tensor(Rotation.random(10, random_state=2).as_matrix())
    t = _translations(10, torch.float64)
    torch.testing.assert_close(allocentric_to_egocentric(egocentric_to_allocentric(R, t), t), R)
    on_axis = torch.tensor([[0.0, 0.0, 0.8]], dtype=torch.float64).expand(10, 3)
    torch.testing.assert_close(egocentric_to_allocentric(R, on_axis), R)


def test_allocentric_rotation_is_what_the_crop_sees():
    """Moving an object sideways while turning it with the viewing rotation leaves the
    directions of its points relative to the ray unchanged: the same allocentric rotation."""
    R_allo = torch.as_tensor(Rotation.from_euler("xyz", [0.3, -0.5, 1.0]).as_matrix())
    points = (
        torch.randn(40, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0)) * 0.05
    )
    views = []
    for t in torch.tensor([[0.0, 0.0, 0.7], [0.25, -0.1, 0.6]], dtype=torch.float64):
        R = allocentric_to_egocentric(R_allo, t)
        V = viewing_rotation(t)
        views.append((points @ R.T + t) @ V)  # camera points expressed in the ray's frame
    torch.testing.assert_close(views[0] - views[0].mean(0), views[1] - views[1].mean(0))


def test_gradients_are_finite():
    t = _translations(4, torch.float64).requires_grad_(True)
    assert torch.autograd.gradcheck(viewing_rotation, (t,))
    K = torch.as_tensor(DEFAULT_K)
    site = torch.tensor([[0.1, -0.1, 0.9]], dtype=torch.float64, requires_grad=True)
    center, size = (
        torch.tensor([[300.0, 200.0]], dtype=torch.float64),
        torch.tensor([80.0], dtype=torch.float64),
    )
    assert torch.autograd.gradcheck(lambda s: site_to_translation(s, K, center, size, 64), (site,))
