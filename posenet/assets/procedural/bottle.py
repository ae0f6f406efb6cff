"""Bottles: closed surfaces of revolution about y with a body, a shoulder, a neck and a cap.

The profile runs from the centre of the (optionally pushed-in) bottom, out along a rounded foot,
up the body (with an optional waist), over the shoulder into the neck, and closes either with a
screw cap or with a lip around a shallow mouth recess. The opening (neck) points toward +y and
the bounding-box centre is the origin.

=====================  ================  ===================================================
parameter              range             meaning
=====================  ================  ===================================================
height                 0.14 .. 0.30      total height including the cap, m
body_radius            0.024 .. 0.045    radius of the body, m
foot_radius_ratio      0.86 .. 1.04      radius at the foot / body_radius
waist_depth            0.0 .. 0.12       inward pinch at mid body, fraction of body_radius
shoulder_fraction      0.08 .. 0.28      height of the shoulder / height
shoulder_roundness     0.0 .. 1.0        0: straight cone, 1: domed shoulder
neck_radius_ratio      0.28 .. 0.55      neck radius / body_radius
neck_fraction          0.06 .. 0.22      height of the neck / height
foot_fillet            0.002 .. 0.008    rounding of the bottom edge, m
punt_depth             0.0 .. 0.008      height of the pushed-in bottom centre, m
cap_height             0.012 .. 0.028    cap height, m (used when has_cap)
cap_overhang           0.0008 .. 0.003   cap radius minus neck radius, m
lip_overhang           0.0005 .. 0.0025  lip radius minus neck radius, m (without cap)
mouth_depth            0.003 .. 0.012    depth of the mouth recess, m (without cap)
has_cap                p = 0.7           screw cap present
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
        "height": (0.14, 0.30),
        "body_radius": (0.024, 0.045),
        "foot_radius_ratio": (0.86, 1.04),
        "waist_depth": (0.0, 0.12),
        "shoulder_fraction": (0.08, 0.28),
        "shoulder_roundness": (0.0, 1.0),
        "neck_radius_ratio": (0.28, 0.55),
        "neck_fraction": (0.06, 0.22),
        "foot_fillet": (0.002, 0.008),
        "punt_depth": (0.0, 0.008),
        "cap_height": (0.012, 0.028),
        "cap_overhang": (0.0008, 0.003),
        "lip_overhang": (0.0005, 0.0025),
        "mouth_depth": (0.003, 0.012),
    },
    features={"has_cap": 0.7},
)


def build(params: Mapping[str, float]) -> trimesh.Trimesh:
    """The bottle mesh of a parameter set (see the table above), metres, y up, centred."""
    PARAMETERS.check(params, "bottle")
    height = params["height"]
    body = params["body_radius"]
    foot = body * params["foot_radius_ratio"]
    neck = body * params["neck_radius_ratio"]
    cap = params["cap_height"] if params["has_cap"] else 0.0
    neck_top = height - cap
    neck_bottom = neck_top - params["neck_fraction"] * height
    shoulder_bottom = neck_bottom - params["shoulder_fraction"] * height
    body_low = 0.2 * shoulder_bottom
    waist = body * (1.0 - params["waist_depth"])
    fillet = params["foot_fillet"]

    # The shoulder's control point slides from the cone's midpoint (straight shoulder) to the
    # corner above the body (a dome tangent to the body and to the neck).
    cone_mid = np.array([0.5 * (body + neck), 0.5 * (shoulder_bottom + neck_bottom)])
    dome = np.array([body, neck_bottom])
    shoulder = (1.0 - params["shoulder_roundness"]) * cone_mid + params["shoulder_roundness"] * dome
    points = [
        (0.0, params["punt_depth"], 0.0),
        (0.8 * foot, 0.0, 0.3 * fillet),
        (foot, 0.0, fillet),
        (body, body_low, fillet),
        (waist, 0.5 * (body_low + shoulder_bottom), 0.3 * shoulder_bottom),
        (body, shoulder_bottom, 0.25 * params["shoulder_fraction"] * height),
        (shoulder[0], shoulder[1], 1.0),
        (neck, neck_bottom, 0.3 * params["shoulder_fraction"] * height),
    ]
    if params["has_cap"]:
        radius = neck + params["cap_overhang"]
        points += [
            (neck, neck_top, 0.0),
            (radius, neck_top, 0.0),
            (radius, height, 0.0015),
            (0.0, height, 0.0),
        ]
    else:
        lip = neck + params["lip_overhang"]
        lip_height = 0.004
        mouth = max(0.5 * neck, neck - 0.003)
        depth = min(params["mouth_depth"], 0.5 * (neck_top - neck_bottom))
        points += [
            (neck, height - lip_height, 0.0),
            (lip, height - lip_height, 0.5 * params["lip_overhang"]),
            (lip, height, 0.5 * params["lip_overhang"]),
            (mouth, height, 0.0),
            (mouth, height - depth, 0.001),
            (0.0, height - depth, 0.0),
        ]
    corners = np.array(points)
    profile = round_corners(corners[:, :2], corners[:, 2], samples=4)
    return assemble([revolve(profile)], center_axes="y")
