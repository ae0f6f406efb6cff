"""Planar polylines for procedural shapes: filleted corners and the validity of revolution profiles.

A revolution profile is a polyline of ``(radius, height)`` points in the half plane
``radius >= 0``. It starts and ends on the axis (radius 0) and stays off the axis in between, so
that revolving it about the height axis gives a closed surface (see
:func:`posenet.assets.procedural.solids.revolve`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["check_revolution_profile", "round_corners"]

# Corners share each segment with their neighbours: each may use a little under half of it so
# that the rounded pieces never meet (which would leave duplicate points).
_MAX_SEGMENT_SHARE = 0.49


def round_corners(
    points: Sequence[Sequence[float]] | np.ndarray,
    corner_lengths: Sequence[float] | np.ndarray,
    samples: int = 5,
) -> np.ndarray:
    """Replace the interior corners of a polyline by circular arcs (fillets).

    The corner at ``points[i]`` is cut at the two points that lie ``corner_lengths[i]`` along
    its two segments, and the cut is bridged by the circular arc tangent to both segments there
    (radius ``length / tan(turn / 2)`` for a turn of angle ``turn``). Lengths are clipped to
    just under half of each adjacent segment so neighbouring arcs never overlap; a length of 0,
    or a corner without a turn, stays as it is.

    Args:
        points: polyline vertices, shape (K, 2), K >= 2.
        corner_lengths: cut length at each vertex, shape (K,); the entries of the two end points
            are ignored.
        samples: points per arc including its two ends, >= 2.

    Returns:
        the rounded polyline, shape (M, 2), starting at ``points[0]`` and ending at
        ``points[-1]``.
    """
    pts = np.asarray(points, dtype=np.float64)
    lengths = np.asarray(corner_lengths, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
        raise ValueError(f"points: expected shape (K, 2) with K >= 2, got {pts.shape}")
    if lengths.shape != (len(pts),):
        raise ValueError(f"corner_lengths: expected shape ({len(pts)},), got {lengths.shape}")
    if not (np.all(np.isfinite(pts)) and np.all(np.isfinite(lengths))):
        raise ValueError("points, corner_lengths: expected finite values, got NaN or inf")
    if np.any(lengths < 0):
        raise ValueError(f"corner_lengths: expected values >= 0, got {lengths.tolist()}")
    if samples < 2:
        raise ValueError(f"samples: expected >= 2, got {samples}")
    fraction = np.linspace(0.0, 1.0, samples)
    out = [pts[0]]
    for i in range(1, len(pts) - 1):
        before, corner, after = pts[i - 1], pts[i], pts[i + 1]
        len_in = float(np.linalg.norm(corner - before))
        len_out = float(np.linalg.norm(after - corner))
        if len_in == 0.0 or len_out == 0.0:
            raise ValueError(f"points: point {i} coincides with a neighbour: {corner.tolist()}")
        u_in, u_out = (corner - before) / len_in, (after - corner) / len_out
        cross = u_in[0] * u_out[1] - u_in[1] * u_out[0]
        turn = float(np.arctan2(cross, np.dot(u_in, u_out)))
        cut = min(float(lengths[i]), _MAX_SEGMENT_SHARE * len_in, _MAX_SEGMENT_SHARE * len_out)
        if cut <= 0.0 or abs(turn) < 1e-9:
            out.append(corner)
            continue
        start = corner - cut * u_in
        radius = cut / np.tan(0.5 * abs(turn))
        # The centre lies on the inner side of the turn, one radius from the tangent point.
        normal = np.sign(turn) * np.array([-u_in[1], u_in[0]])
        centre = start + radius * normal
        offset = start - centre
        angle = turn * fraction
        cos, sin = np.cos(angle)[:, None], np.sin(angle)[:, None]
        rotated = np.concatenate(
            [cos * offset[0] - sin * offset[1], sin * offset[0] + cos * offset[1]], axis=1
        )
        out.extend(centre + rotated)
    out.append(pts[-1])
    return np.asarray(out)


def check_revolution_profile(profile: np.ndarray, name: str = "profile") -> None:
    """Raise ValueError unless ``profile`` revolves into a closed, non-self-intersecting surface.

    Args:
        profile: ``(radius, height)`` points, shape (M, 2), M >= 3.
        name: how the profile is called in the error message.

    Convention:
        The first and last points lie on the axis (radius 0), all others strictly off it; no
        two consecutive points coincide and no two non-adjacent segments touch.
    """
    p = np.asarray(profile, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < 3:
        raise ValueError(f"{name}: expected shape (M, 2) with M >= 3, got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{name}: expected finite values, got NaN or inf")
    scale = max(float(np.ptp(p, axis=0).max()), 1e-12)
    tol = 1e-9 * scale
    if abs(p[0, 0]) > tol or abs(p[-1, 0]) > tol:
        raise ValueError(
            f"{name}: expected both end points on the axis (radius 0), got radii {p[0, 0]} and "
            f"{p[-1, 0]}"
        )
    if np.any(p[1:-1, 0] <= tol):
        bad = int(np.nonzero(p[1:-1, 0] <= tol)[0][0]) + 1
        raise ValueError(
            f"{name}: interior point {bad} is on or across the axis: {p[bad].tolist()}"
        )
    steps = np.linalg.norm(np.diff(p, axis=0), axis=1)
    if np.any(steps <= tol):
        bad = int(np.argmin(steps))
        raise ValueError(f"{name}: points {bad} and {bad + 1} coincide: {p[bad].tolist()}")
    i, j = np.triu_indices(len(p) - 1, k=2)
    hit = _segments_touch(p[i], p[i + 1], p[j], p[j + 1], tol)
    if np.any(hit):
        first = int(np.argmax(hit))
        raise ValueError(
            f"{name}: segment {i[first]} touches segment {j[first]}; the profile is not simple"
        )


def _segments_touch(
    p: np.ndarray, q: np.ndarray, r: np.ndarray, s: np.ndarray, tol: float
) -> np.ndarray:
    """Whether segment ``p[k] q[k]`` touches segment ``r[k] s[k]``, shape (K,) from (K, 2) each."""

    def side(o: np.ndarray, a: np.ndarray, x: np.ndarray) -> np.ndarray:
        # Signed distance of x from the line o-a, in length units.
        d = a - o
        return (d[:, 0] * (x[:, 1] - o[:, 1]) - d[:, 1] * (x[:, 0] - o[:, 0])) / np.linalg.norm(
            d, axis=1
        )

    def within(o: np.ndarray, a: np.ndarray, x: np.ndarray) -> np.ndarray:
        return np.all((x >= np.minimum(o, a) - tol) & (x <= np.maximum(o, a) + tol), axis=1)

    d1, d2 = side(r, s, p), side(r, s, q)
    d3, d4 = side(p, q, r), side(p, q, s)
    proper = (d1 * d2 < 0) & (d3 * d4 < 0)
    touching = (
        ((np.abs(d1) <= tol) & within(r, s, p))
        | ((np.abs(d2) <= tol) & within(r, s, q))
        | ((np.abs(d3) <= tol) & within(p, q, r))
        | ((np.abs(d4) <= tol) & within(p, q, s))
    )
    return proper | touching
