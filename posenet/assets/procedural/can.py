"""Cans: closed cylinders about y with optional tapered lips, a rim and a recessed lid.

From the bottom centre (raised by a concave dome) the profile goes out to the foot, up an
optional bottom taper to the full radius, up the body, in along an optional top taper (the neck
of a beverage can), over a rim bead and down into the recessed lid, which faces +y. The
bounding-box centre is the origin.

=====================  ================  ===================================================
parameter              range             meaning
=====================  ================  ===================================================
height                 0.06 .. 0.17      total height, m
radius                 0.026 .. 0.045    body radius, m
top_taper_height       0.004 .. 0.014    height of the top taper, m (used when has_top_lip)
top_radius_ratio       0.82 .. 0.95      radius at the rim / radius (used when has_top_lip)
bottom_taper_height    0.003 .. 0.01     height of the bottom taper, m (when has_bottom_lip)
foot_radius_ratio      0.75 .. 0.93      radius of the foot / radius (when has_bottom_lip)
rim_height             0.0015 .. 0.003   height of the rim bead, m
rim_width              0.0015 .. 0.003   radial width of the rim bead, m
lid_recess             0.002 .. 0.006    depth of the lid below the rim, m
dome_depth             0.0 .. 0.008      height of the concave bottom centre, m
has_top_lip            p = 0.8           the body narrows toward the rim
has_bottom_lip         p = 0.7           the body narrows toward the foot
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
        "height": (0.06, 0.17),
        "radius": (0.026, 0.045),
        "top_taper_height": (0.004, 0.014),
        "top_radius_ratio": (0.82, 0.95),
        "bottom_taper_height": (0.003, 0.01),
        "foot_radius_ratio": (0.75, 0.93),
        "rim_height": (0.0015, 0.003),
        "rim_width": (0.0015, 0.003),
        "lid_recess": (0.002, 0.006),
        "dome_depth": (0.0, 0.008),
    },
    features={"has_top_lip": 0.8, "has_bottom_lip": 0.7},
)


def build(params: Mapping[str, float]) -> trimesh.Trimesh:
    """The can mesh of a parameter set (see the table above), metres, y up, centred."""
    PARAMETERS.check(params, "can")
    height = params["height"]
    radius = params["radius"]
    rim_height = params["rim_height"]
    rim_width = params["rim_width"]
    points = [(0.0, params["dome_depth"], 0.0)]
    if params["has_bottom_lip"]:
        points += [
            (params["foot_radius_ratio"] * radius, 0.0, 0.001),
            (radius, params["bottom_taper_height"], 0.003),
        ]
    else:
        points += [(radius, 0.0, 0.0015)]
    if params["has_top_lip"]:
        top = params["top_radius_ratio"] * radius
        shoulder = height - rim_height - params["top_taper_height"]
        points += [(radius, shoulder, 0.003), (top, height - rim_height, 0.001)]
    else:
        top = radius
    points += [
        (top, height, 0.5 * rim_width),
        (top - rim_width, height, 0.5 * rim_width),
        (top - rim_width, height - params["lid_recess"], 0.0008),
        (0.0, height - params["lid_recess"], 0.0),
    ]
    corners = np.array(points)
    profile = round_corners(corners[:, :2], corners[:, 2], samples=4)
    return assemble([revolve(profile)], center_axes="y")
