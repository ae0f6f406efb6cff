"""Bowls: open surfaces of revolution about y, modelled as a closed shell with wall thickness.

The outer wall rises from a flat bottom of radius ``foot_radius_ratio * radius`` to the rim as
``r(y) = r_foot + (radius - r_foot) * (y / height) ** wall_exponent`` (exponent 1: a cone,
smaller: rounder; below 1 the wall meets the bottom tangentially). The inner wall follows the
same law between the inner bottom and the rim, ``wall_thickness`` further in, so the shell is at
least that thick horizontally everywhere and never self-intersects. Outer and inner wall are
joined by a rounded rim, so the mesh is watertight while the bowl is open toward +y. An optional
foot ring raises the outer bottom centre. The bounding-box centre is the origin.

=====================  ================  ===================================================
parameter              range             meaning
=====================  ================  ===================================================
radius                 0.05 .. 0.11      outer radius at the rim, m
height_ratio           0.4 .. 0.85       height (without the rim rounding) / radius
foot_radius_ratio      0.25 .. 0.6       radius of the flat bottom / radius
wall_exponent          0.35 .. 0.8       shape of the wall (see above)
wall_thickness         0.0025 .. 0.006   horizontal wall thickness, m
bottom_thickness       0.003 .. 0.007    thickness of the bottom, m
foot_ring_height       0.002 .. 0.006    height of the foot ring, m (used when has_foot_ring)
has_foot_ring          p = 0.5           the bottom stands on a ring
=====================  ================  ===================================================
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import trimesh

from posenet.assets.procedural.parameters import ParameterSpace
from posenet.assets.procedural.profiles import round_corners
from posenet.assets.procedural.solids import assemble, revolve

__all__ = ["PARAMETERS", "build"]

PARAMETERS = ParameterSpace(
    ranges={
        "radius": (0.05, 0.11),
        "height_ratio": (0.4, 0.85),
        "foot_radius_ratio": (0.25, 0.6),
        "wall_exponent": (0.35, 0.8),
        "wall_thickness": (0.0025, 0.006),
        "bottom_thickness": (0.003, 0.007),
        "foot_ring_height": (0.002, 0.006),
    },
    features={"has_foot_ring": 0.5},
)

_WALL_SAMPLES = 12


def build(params: Mapping[str, float]) -> trimesh.Trimesh:
    """The bowl mesh of a parameter set (see the table above), metres, y up, centred."""
    PARAMETERS.check(params, "bowl")
    radius = params["radius"]
    height = params["height_ratio"] * radius
    foot = params["foot_radius_ratio"] * radius
    exponent = params["wall_exponent"]
    wall = params["wall_thickness"]
    ring = params["foot_ring_height"] if params["has_foot_ring"] else 0.0
    inner_bottom = ring + params["bottom_thickness"]
    inner_foot = foot - wall

    # Samples uniform in radius: dense in height where the wall is flat, near the bottom.
    u = np.linspace(0.0, 1.0, _WALL_SAMPLES + 1)[1:] ** (1.0 / exponent)
    outer_wall = np.stack([foot + (radius - foot) * u**exponent, height * u], axis=1)
    inner_y = inner_bottom + (height - inner_bottom) * u
    inner_wall = np.stack(
        [inner_foot + (radius - wall - inner_foot) * u**exponent, inner_y], axis=1
    )

    if ring:
        ring_inner = foot - min(1.5 * wall, 0.5 * foot)
        bottom = [
            (0.0, ring, 0.0),
            (ring_inner, ring, 0.0),
            (ring_inner, 0.0, 0.0),
            (foot, 0.0, 0.0),
        ]
    else:
        bottom = [(0.0, 0.0, 0.0), (foot, 0.0, 0.0)]
    rim = [
        (radius, height + 0.5 * wall, 0.5 * wall),
        (radius - wall, height + 0.5 * wall, 0.5 * wall),
    ]
    corners = np.concatenate(
        [
            np.array(bottom),
            np.column_stack([outer_wall, np.zeros(len(outer_wall))]),
            np.array(rim),
            np.column_stack([inner_wall[::-1], np.zeros(len(inner_wall))]),
            np.array([(inner_foot, inner_bottom, 0.0), (0.0, inner_bottom, 0.0)]),
        ]
    )
    profile = round_corners(corners[:, :2], corners[:, 2], samples=5)
    return assemble([revolve(profile)], center_axes="y")
