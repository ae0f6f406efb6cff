"""Filleted polylines and the validity check of revolution profiles."""

from __future__ import annotations

import numpy as np
import pytest

from posenet.assets.procedural.profiles import check_revolution_profile, round_corners


def test_zero_lengths_keep_the_polyline():
    points = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0], [0.0, 2.0]])
    np.testing.assert_array_equal(round_corners(points, np.zeros(4)), points)


@pytest.mark.parametrize("turn_degrees", [30.0, 90.0, 135.0, -60.0])
def test_fillet_is_the_tangent_circular_arc(turn_degrees):
    # Corner at the origin: in along +x, out at the given turn. Analytic fillet of cut L:
    # radius L / tan(|turn| / 2), centre at (-L, +-radius), arc from (-L, 0) to L * out.
    turn = np.radians(turn_degrees)
    out = np.array([np.cos(turn), np.sin(turn)])
    cut = 0.3
    points = np.array([[-1.0, 0.0], [0.0, 0.0], out])
    arc = round_corners(points, [0.0, cut, 0.0], samples=9)[1:-1]
    radius = cut / np.tan(abs(turn) / 2)
    centre = np.array([-cut, np.sign(turn) * radius])
    np.testing.assert_allclose(np.linalg.norm(arc - centre, axis=1), radius, rtol=1e-12)
    np.testing.assert_allclose(arc[0], [-cut, 0.0], atol=1e-12)
    np.testing.assert_allclose(arc[-1], cut * out, atol=1e-12)
    # Tangent continuity: the first and last arc steps follow the two segments.
    first, last = arc[1] - arc[0], arc[-1] - arc[-2]
    assert np.dot(first / np.linalg.norm(first), [1.0, 0.0]) > np.cos(abs(turn) / 8 + 1e-9)
    assert np.dot(last / np.linalg.norm(last), out) > np.cos(abs(turn) / 8 + 1e-9)


def test_long_cuts_are_clipped_so_arcs_never_meet():
    points = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.1], [0.0, 0.1]])
    rounded = round_corners(points, [0.0, 5.0, 5.0, 0.0], samples=5)
    steps = np.linalg.norm(np.diff(rounded, axis=0), axis=1)
    assert steps.min() > 1e-4
    # Both arcs cut at most 49 % of the short middle segment.
    middle = rounded[(rounded[:, 0] > 1.0 - 1e-12)]
    np.testing.assert_allclose(middle[:, 1], [0.049, 0.051], atol=1e-12)


def test_collinear_corner_is_kept():
    points = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    np.testing.assert_allclose(round_corners(points, [0.0, 0.5, 0.0]), points)


@pytest.mark.parametrize(
    ("points", "lengths", "samples", "message"),
    [
        (np.zeros((1, 2)), [0.0], 5, "points"),
        (np.zeros((3, 3)), [0.0] * 3, 5, "points"),
        ([[0, 0], [1, 0], [1, 1]], [0.0, 0.1], 5, "corner_lengths"),
        ([[0, 0], [1, 0], [1, 1]], [0.0, -0.1, 0.0], 5, "corner_lengths"),
        ([[0, 0], [np.nan, 0], [1, 1]], [0.0, 0.1, 0.0], 5, "finite"),
        ([[0, 0], [1, 0], [1, 1]], [0.0, 0.1, 0.0], 1, "samples"),
        ([[0, 0], [0, 0], [1, 1]], [0.0, 0.1, 0.0], 5, "coincides"),
    ],
)
def test_round_corners_bad_input(points, lengths, samples, message):
    with pytest.raises(ValueError, match=message):
        round_corners(points, lengths, samples)


def test_valid_profile_passes():
    check_revolution_profile(
        np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.5, 1.0], [0.5, 0.2], [0.0, 0.2]])
    )


@pytest.mark.parametrize(
    ("profile", "message"),
    [
        ([[0.1, 0.0], [1.0, 0.0], [0.0, 1.0]], "end points on the axis"),
        ([[0.0, 0.0], [1.0, 0.0], [0.0, 0.5], [1.0, 1.0], [0.0, 1.0]], "on or across the axis"),
        ([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 1.0]], "coincide"),
        ([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.5, -0.5], [0.0, -0.2]], "not simple"),
        ([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.5, 0.0], [0.0, 0.5]], "not simple"),
        ([[0.0, 0.0], [np.inf, 0.0], [0.0, 1.0]], "finite"),
        ([[0.0, 0.0], [0.0, 1.0]], "M >= 3"),
    ],
)
def test_invalid_profiles_are_rejected(profile, message):
    with pytest.raises(ValueError, match=message):
        check_revolution_profile(np.array(profile, dtype=np.float64))
