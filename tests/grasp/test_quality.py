import math

import numpy as np
import pytest
import torch
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from posenet.grasp.quality import (
    FRICTION_GRID,
    force_closure,
    friction_labels,
    graspnet_score,
    min_friction,
)


def _tilted(direction: np.ndarray, angle: float, rng: np.random.Generator) -> np.ndarray:
    """A unit vector at ``angle`` from ``direction``, at a random azimuth."""
    helper = rng.normal(size=3)
    side = np.cross(direction, helper)
    side /= np.linalg.norm(side)
    return math.cos(angle) * direction + math.sin(angle) * side


def _two_contacts(tilt1: float, tilt2: float, seed: int):
    """Two contacts 4 cm apart whose inward normals are tilted by the given angles from the
    contact line (outward normals returned)."""
    rng = np.random.default_rng(seed)
    p1 = rng.uniform(-0.02, 0.02, 3)
    u = _tilted(np.array([1.0, 0.0, 0.0]), rng.uniform(0, math.pi), rng)
    p2 = p1 + 0.04 * u
    n1 = -_tilted(u, tilt1, rng)  # inward -n1 along +u
    n2 = _tilted(u, tilt2, rng)  # inward -n2 along -u
    return p1, n1, p2, n2


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_twenty_degree_tilt_holds_exactly_from_tan_twenty(dtype):
    tilt = math.radians(20.0)
    p1 = torch.tensor([0.0, -0.02, 0.0], dtype=dtype)
    p2 = torch.tensor([0.0, 0.02, 0.0], dtype=dtype)
    n1 = torch.tensor([math.sin(tilt), -math.cos(tilt), 0.0], dtype=dtype)
    n2 = torch.tensor([-math.sin(tilt), math.cos(tilt), 0.0], dtype=dtype)
    mu_min = min_friction(p1, n1, p2, n2)
    assert mu_min.dtype == dtype
    tol = 1e-6 if dtype == torch.float32 else 1e-12
    assert float(mu_min) == pytest.approx(math.tan(tilt), abs=tol)
    grid = [math.tan(tilt) * (1 - 1e-4), math.tan(tilt) * (1 + 1e-4), 0.2, 0.4]
    assert friction_labels(mu_min, grid).tolist() == [False, True, False, True]


def test_cylinder_grasp_flips_at_the_analytic_offset():
    # Contacts on a circle of radius R at offset d from the centre, closing perpendicular to the
    # offset: the normals are radial, tilted by asin(d / R) from the contact line, so
    # mu_min = d / sqrt(R^2 - d^2), which equals mu at d = R mu / sqrt(1 + mu^2).
    radius = 0.03
    for mu in FRICTION_GRID:
        flip = radius * mu / math.sqrt(1 + mu**2)
        offsets = torch.tensor([flip * (1 - 1e-6), flip * (1 + 1e-6)], dtype=torch.float64)
        half = torch.sqrt(radius**2 - offsets**2)
        zero = torch.zeros_like(offsets)
        p1 = torch.stack([offsets, -half, zero], dim=-1)
        p2 = torch.stack([offsets, half, zero], dim=-1)
        mu_min = min_friction(p1, p1 / radius, p2, p2 / radius)
        np.testing.assert_allclose(mu_min.numpy(), (offsets / half).numpy(), rtol=1e-12)
        assert friction_labels(mu_min, [mu]).squeeze(-1).tolist() == [True, False]


def test_inward_normal_pointing_away_needs_infinite_friction():
    p1, p2 = torch.tensor([0.0, 0.0, 0.0]), torch.tensor([0.0, 0.05, 0.0])
    outward_wrong_side = torch.tensor([0.0, 1.0, 0.0])  # -n1 points away from p2
    n2 = torch.tensor([0.0, 1.0, 0.0])
    assert math.isinf(float(min_friction(p1, outward_wrong_side, p2, n2)))
    perpendicular = torch.tensor([1.0, 0.0, 0.0])
    assert math.isinf(float(min_friction(p1, perpendicular, p2, n2)))
    assert float(graspnet_score(min_friction(p1, outward_wrong_side, p2, n2))) == 0.0


def test_min_friction_is_symmetric_and_invariant_to_rigid_motions():
    rng = np.random.default_rng(0)
    cases = [_two_contacts(rng.uniform(0, 1.2), rng.uniform(0, 1.2), s) for s in range(20)]
    p1, n1, p2, n2 = (torch.tensor(np.stack(c)) for c in zip(*cases))
    reference = min_friction(p1, n1, p2, n2)
    np.testing.assert_allclose(min_friction(p2, n2, p1, n1).numpy(), reference.numpy(), rtol=1e-12)
    R = torch.tensor(Rotation.random(random_state=1).as_matrix())
    t = torch.tensor([0.3, -0.2, 0.5], dtype=torch.float64)
    moved = min_friction(p1 @ R.T + t, n1 @ R.T, p2 @ R.T + t, n2 @ R.T)
    np.testing.assert_allclose(moved.numpy(), reference.numpy(), rtol=1e-9)
    # Oracle: the angles from scipy-independent arithmetic.
    u = (p2 - p1) / (p2 - p1).norm(dim=-1, keepdim=True)
    angle1 = torch.acos((-n1 * u).sum(-1).clamp(-1, 1))
    angle2 = torch.acos((n2 * u).sum(-1).clamp(-1, 1))
    np.testing.assert_allclose(
        reference.numpy(), torch.tan(torch.maximum(angle1, angle2)).numpy(), rtol=1e-9
    )


def test_min_friction_broadcasts_batch_dimensions():
    p1 = torch.zeros(4, 1, 3)
    p1[..., 1] = -0.02
    p2 = torch.tensor([0.0, 0.02, 0.0])
    n1 = torch.tensor([0.0, -1.0, 0.0]).expand(4, 5, 3)
    n2 = torch.tensor([0.0, 1.0, 0.0])
    mu_min = min_friction(p1, n1, p2, n2)
    assert mu_min.shape == (4, 5)
    assert torch.all(mu_min == 0)


def test_min_friction_gradcheck():
    p1, n1, p2, n2 = (
        torch.tensor(x, dtype=torch.float64, requires_grad=True)
        for x in _two_contacts(0.3, 0.5, seed=4)
    )
    assert torch.autograd.gradcheck(min_friction, (p1, n1, p2, n2))


def test_perfectly_antipodal_contacts_have_finite_gradients():
    p1 = torch.tensor([0.0, -0.02, 0.0], requires_grad=True)
    n1 = torch.tensor([0.0, -1.0, 0.0], requires_grad=True)
    mu = min_friction(p1, n1, torch.tensor([0.0, 0.02, 0.0]), torch.tensor([0.0, 1.0, 0.0]))
    mu.backward()
    assert mu.item() == 0.0
    assert torch.isfinite(p1.grad).all() and torch.isfinite(n1.grad).all()


@pytest.mark.parametrize(
    "override, match",
    [
        ({"n1": torch.tensor([0.0, -2.0, 0.0])}, "n1: expected unit normals"),
        ({"n2": torch.tensor([0.0, 0.5, 0.0])}, "n2: expected unit normals"),
        ({"p1": torch.tensor([float("nan"), 0.0, 0.0])}, "p1: contains NaN"),
        ({"p2": torch.zeros(2)}, r"p2: expected shape \(\.\.\., 3\)"),
        ({"p2": torch.tensor([0.0, -0.02, 0.0])}, "coincident"),
        ({"p1": torch.zeros(2, 3), "p2": torch.ones(3, 3)}, "do not broadcast"),
    ],
)
def test_min_friction_rejects_bad_inputs(override, match):
    args = {
        "p1": torch.tensor([0.0, -0.02, 0.0]),
        "n1": torch.tensor([0.0, -1.0, 0.0]),
        "p2": torch.tensor([0.0, 0.02, 0.0]),
        "n2": torch.tensor([0.0, 1.0, 0.0]),
    }
    args.update(override)
    with pytest.raises(ValueError, match=match):
        min_friction(**args)


def test_two_hard_contacts_never_reach_rank_six():
    for seed in range(10):
        p1, n1, p2, n2 = _two_contacts(0.0 if seed == 0 else 0.2, 0.1, seed)
        result = force_closure(np.stack([p1, p2]), np.stack([n1, n2]), mu=1.0)
        assert result.rank.item() <= 5
        assert not result.holds.item()
        assert result.epsilon.item() == 0.0
        assert result.reason.startswith("rank<6") and "soft_finger=True" in result.reason


def test_lp_hull_and_closed_form_agree_on_two_soft_contacts():
    # The 8-edge cone is inscribed in the circular one: directions with tan(angle) between
    # mu cos(pi / 8) and mu are inside one and not the other, so those cases are left out.
    rng = np.random.default_rng(7)
    verdicts = []
    for seed in range(40):
        tilts = rng.uniform(0.0, math.radians(55.0), 2)
        mu = float(rng.choice(FRICTION_GRID))
        worst = math.tan(tilts.max())
        if mu * math.cos(math.pi / 8) - 0.02 < worst < mu + 0.02:
            continue
        p1, n1, p2, n2 = _two_contacts(*tilts, seed)
        closed = float(min_friction(*(torch.tensor(x) for x in (p1, n1, p2, n2)))) <= mu
        points, normals = np.stack([p1, p2]), np.stack([n1, n2])
        lp = force_closure(points, normals, mu, soft_finger=True, method="lp")
        hull = force_closure(points, normals, mu, soft_finger=True, method="hull")
        assert lp.holds.item() == hull.holds.item() == closed
        assert lp.epsilon.item() == pytest.approx(hull.epsilon.item(), abs=1e-12)
        assert (lp.epsilon.item() > 0) == closed
        verdicts.append(closed)
    assert len(verdicts) >= 25 and any(verdicts) and not all(verdicts)


def test_box_squeezed_across_opposite_faces_holds():
    half = np.array([0.02, 0.03, 0.015])
    # Two soft fingers on the +-y faces.
    points = np.array([[0.0, -half[1], 0.0], [0.0, half[1], 0.0]])
    normals = np.array([[0.0, -1.0, 0.0], [0.0, 1.0, 0.0]])
    result = force_closure(points, normals, mu=0.2, soft_finger=True)
    assert result.holds.item() and result.reason == "force closure" and result.epsilon.item() > 0
    # Two flat pads, each touching at two points: four hard contacts hold too.
    pads = np.array(
        [
            [0.005, -half[1], 0.0],
            [-0.005, -half[1], 0.0],
            [0.005, half[1], 0.0],
            [-0.005, half[1], 0.0],
        ]
    )
    pad_normals = np.repeat(normals, 2, axis=0)
    hard = force_closure(pads, pad_normals, mu=0.2, soft_finger=False, method="hull")
    assert hard.holds.item() and hard.rank.item() == 6


def test_contacts_all_pushing_the_same_way_are_not_in_force_closure():
    points = np.array([[0.0, 0.0, 0.0], [0.02, 0.0, 0.0], [0.0, 0.0, 0.02], [0.02, 0.0, 0.02]])
    normals = np.tile([0.0, -1.0, 0.0], (4, 1))
    for method in ("lp", "hull"):
        result = force_closure(points, normals, mu=0.5, method=method)
        assert result.rank.item() == 6
        assert not result.holds.item() and "not strictly inside" in result.reason


def _wrenches(points, normals, mu, edges, torsion, center):
    # The documented wrench columns, rebuilt independently of the implementation.
    length = np.linalg.norm(points - center, axis=1).max()
    columns = []
    for p, n in zip(points, normals):
        inward = -n
        a = np.cross(inward, [1.0, 0.0, 0.0] if abs(inward[0]) < 0.9 else [0.0, 1.0, 0.0])
        a /= np.linalg.norm(a)
        b = np.cross(inward, a)
        for k in range(edges):
            phi = 2 * math.pi * k / edges
            f = inward + mu * (math.cos(phi) * a + math.sin(phi) * b)
            tau = np.cross(p - center, f) / length
            for sign in (1.0, -1.0):
                columns.append(np.concatenate([f, tau + sign * torsion * inward / length]))
    return np.array(columns)


def test_epsilon_is_the_smallest_support_value():
    # For an origin inside the hull, epsilon = min over unit directions d of max_i d . w_i.
    p1, n1, p2, n2 = _two_contacts(0.1, 0.2, seed=11)
    points, normals = np.stack([p1, p2]), np.stack([n1, n2])
    result = force_closure(points, normals, 0.8, soft_finger=True, torsional_friction=0.01)
    assert result.holds.item()
    wrenches = _wrenches(points, normals, 0.8, 8, 0.01, points.mean(axis=0))
    rng = np.random.default_rng(0)

    def support(d):
        d = d / np.linalg.norm(d)
        return float((wrenches @ d).max())

    directions = rng.normal(size=(3000, 6))
    values = [support(d) for d in directions]
    assert min(values) >= result.epsilon.item() - 1e-9
    best = min(
        minimize(support, directions[i], method="Nelder-Mead", options={"maxiter": 4000}).fun
        for i in np.argsort(values)[:8]
    )
    assert best == pytest.approx(result.epsilon.item(), rel=0.03)


def test_epsilon_is_rigid_invariant_and_grows_with_friction():
    p1, n1, p2, n2 = _two_contacts(0.2, 0.1, seed=5)
    points, normals = np.stack([p1, p2]), np.stack([n1, n2])
    base = force_closure(points, normals, 0.6, soft_finger=True)
    shifted = force_closure(points + [0.1, 0.2, 0.3], normals, 0.6, soft_finger=True)
    assert shifted.epsilon.item() == pytest.approx(base.epsilon.item(), rel=1e-9)
    # A rotation turns the cones' edges about their axes, so only the limit of many edges is
    # rotation invariant.
    R = Rotation.random(random_state=3).as_matrix()
    fine = [
        force_closure(p, n, 0.6, soft_finger=True, num_edges=16).epsilon.item()
        for p, n in ((points, normals), (points @ R.T, normals @ R.T))
    ]
    assert fine[1] == pytest.approx(fine[0], rel=0.01)
    eps = [
        force_closure(points, normals, mu, soft_finger=True).epsilon.item()
        for mu in (0.4, 0.6, 0.8, 1.2)
    ]
    assert all(b > a for a, b in zip(eps, eps[1:]))


def test_force_closure_is_batched():
    cases = [_two_contacts(0.1, 0.1, s) for s in range(6)]
    points = torch.tensor(np.stack([np.stack([c[0], c[2]]) for c in cases])).reshape(2, 3, 2, 3)
    normals = torch.tensor(np.stack([np.stack([c[1], c[3]]) for c in cases])).reshape(2, 3, 2, 3)
    result = force_closure(points, normals, 0.5, soft_finger=True)
    assert result.holds.shape == result.epsilon.shape == result.rank.shape == (2, 3)
    assert torch.all(result.holds)
    assert (
        len(result.reason) == 2
        and len(result.reason[0]) == 3
        and result.reason[1][2] == "force closure"
    )
    single = force_closure(points[1, 2], normals[1, 2], 0.5, soft_finger=True)
    assert single.epsilon.item() == pytest.approx(result.epsilon[1, 2].item())


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"mu": 0.0}, "mu: expected a positive"),
        ({"mu": -0.3}, "mu: expected a positive"),
        (
            {"normals": np.array([[0.0, -1.1, 0.0], [0.0, 1.0, 0.0]])},
            "normals: expected unit normals",
        ),
        ({"normals": np.array([[0.0, -1.0, 0.0]])}, "normals: expected the shape of points"),
        ({"points": np.array([[np.inf, 0, 0], [0, 0.02, 0]])}, "points: contains NaN"),
        ({"num_edges": 2}, "num_edges"),
        ({"method": "qp"}, r"method: unknown 'qp'.*\['hull', 'lp'\]"),
        ({"torque_scale": 0.0}, "torque_scale"),
    ],
)
def test_force_closure_rejects_bad_inputs(kwargs, match):
    args = {
        "points": np.array([[0.0, -0.02, 0.0], [0.0, 0.02, 0.0]]),
        "normals": np.array([[0.0, -1.0, 0.0], [0.0, 1.0, 0.0]]),
        "mu": 0.5,
    }
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        force_closure(**args)


def test_friction_grid_and_graspnet_score():
    assert FRICTION_GRID == pytest.approx((0.2, 0.4, 0.6, 0.8, 1.0, 1.2))
    scores = graspnet_score(np.array([0.0, 0.2, 1.0, 1.2, np.inf]))
    np.testing.assert_allclose(scores, [1.1, 0.9, 0.1, 0.0, 0.0])
    labels = friction_labels(np.array([0.1, 0.5, np.inf]))
    assert labels.shape == (3, 6)
    assert (
        labels[0].all()
        and labels[1].tolist() == [False, False, True, True, True, True]
        and not labels[2].any()
    )
    with pytest.raises(ValueError, match="mu_grid"):
        friction_labels(np.array([0.1]), [0.2, -0.4])
