"""Cameras: a body with rounded or bevelled edges, a stepped lens toward +z, an optional grip
and an optional top bump (viewfinder or flash).

The body is a box with rounded vertical corners whose top and bottom edges are cut by an edge
profile blended between a chamfer (``edge_roundness`` 0) and a quarter circle (1). The lens is a
surface of revolution about an axis parallel to z: a mount, a barrel with a focus ring, a front
rim and a recessed front glass; it starts inside the body and protrudes from the front face
(z > 0). The grip is a rounded block on the -x side (the user's right hand) protruding less than
the lens, and the top bump sits on the body above the lens. All parts are watertight and
overlap inside the body; the assembly is translated so that its bounding-box centre is the
origin.

=====================  ================  ===================================================
parameter              range             meaning
=====================  ================  ===================================================
body_width             0.09 .. 0.15      body size along x, m
body_height_ratio      0.55 .. 0.78      body size along y / body_width
body_depth             0.03 .. 0.065     body size along z, m
corner_radius          0.004 .. 0.012    rounding of the vertical body edges, m (clipped to
                                         fit thin bodies)
edge_size              0.002 .. 0.008    size of the top and bottom edge cut, m
edge_roundness         0.0 .. 1.0        0: chamfered edges, 1: rounded edges
lens_radius_ratio      0.25 .. 0.36      lens radius / body height
lens_length            0.02 .. 0.09      protrusion of the lens from the front face, m
lens_taper             0.8 .. 1.0        front barrel radius / lens radius
focus_ring             0.001 .. 0.003    focus ring radius minus lens radius, m
lens_offset_x          0.0 .. 1.0        lens position across the free width (0: -x, 1: +x)
lens_offset_y          0.3 .. 0.6        lens position across the free height (0: bottom, 1: top)
grip_width_ratio       0.16 .. 0.26      grip size along x / body_width (when has_grip)
grip_depth             0.01 .. 0.028     grip protrusion from the front face, m (when has_grip)
grip_height_ratio      0.75 .. 0.95      grip height / body height (when has_grip)
bump_width_ratio       0.22 .. 0.42      bump width / body_width (when has_bump)
bump_height            0.008 .. 0.022    bump height above the body, m (when has_bump)
bump_depth_ratio       0.5 .. 0.9        bump depth / body_depth (when has_bump)
bump_taper             0.45 .. 0.85      bump top width / bottom width (when has_bump)
has_grip               p = 0.65          a hand grip on the -x side
has_bump               p = 0.6           a viewfinder or flash bump on top
=====================  ================  ===================================================

The grip protrudes at most 70 % of the lens length, so the lens always reaches farthest along +z.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import trimesh

from posenet.assets.procedural.parameters import ParameterSpace
from posenet.assets.procedural.profiles import round_corners
from posenet.assets.procedural.solids import (
    assemble,
    loft,
    revolve,
    rotation_about_x,
    transformed,
)

__all__ = ["PARAMETERS", "build"]

PARAMETERS = ParameterSpace(
    ranges={
        "body_width": (0.09, 0.15),
        "body_height_ratio": (0.55, 0.78),
        "body_depth": (0.03, 0.065),
        "corner_radius": (0.004, 0.012),
        "edge_size": (0.002, 0.008),
        "edge_roundness": (0.0, 1.0),
        "lens_radius_ratio": (0.25, 0.36),
        "lens_length": (0.02, 0.09),
        "lens_taper": (0.8, 1.0),
        "focus_ring": (0.001, 0.003),
        "lens_offset_x": (0.0, 1.0),
        "lens_offset_y": (0.3, 0.6),
        "grip_width_ratio": (0.16, 0.26),
        "grip_depth": (0.01, 0.028),
        "grip_height_ratio": (0.75, 0.95),
        "bump_width_ratio": (0.22, 0.42),
        "bump_height": (0.008, 0.022),
        "bump_depth_ratio": (0.5, 0.9),
        "bump_taper": (0.45, 0.85),
    },
    features={"has_grip": 0.65, "has_bump": 0.6},
)

_EDGE_STEPS = 3
# Parts reach this far into the body so that no gap shows at their seams.
_EMBED = 0.003


def _body(
    half_x: float, half_y: float, half_z: float, radius: float, edge: float, roundness: float
) -> trimesh.Trimesh:
    """The body loft: the top and bottom faces are inset by ``edge`` and joined to the sides by
    the edge cut."""
    phase = 0.5 * np.pi * np.arange(_EDGE_STEPS + 1) / _EDGE_STEPS
    # (rise from the face, inset from the sides) along the cut, from the face to the side.
    share = phase / (0.5 * np.pi)
    chamfer = np.stack([edge * share, edge * (1.0 - share)], axis=1)
    arc = np.stack([edge * (1.0 - np.cos(phase)), edge * (1.0 - np.sin(phase))], axis=1)
    cut = (1.0 - roundness) * chamfer + roundness * arc
    layers = [(-half_y + rise, half_x - inset, half_z - inset, radius) for rise, inset in cut]
    layers += [(half_y - rise, half_x - inset, half_z - inset, radius) for rise, inset in cut[::-1]]
    return loft(layers)


def build(params: Mapping[str, float]) -> trimesh.Trimesh:
    """The camera mesh of a parameter set (see the table above), metres, lens toward +z."""
    PARAMETERS.check(params, "camera")
    width = params["body_width"]
    height = params["body_height_ratio"] * width
    depth = params["body_depth"]
    half_x, half_y, half_z = 0.5 * width, 0.5 * height, 0.5 * depth
    edge = params["edge_size"]
    # Inset outlines keep the corner radius, which must stay below their half sizes.
    corner = min(params["corner_radius"], 0.6 * (min(half_x, half_z) - edge))
    parts = [_body(half_x, half_y, half_z, corner, edge, params["edge_roundness"])]

    grip_width = params["grip_width_ratio"] * width if params["has_grip"] else 0.0
    lens_radius = params["lens_radius_ratio"] * height
    outer_radius = lens_radius + params["focus_ring"]
    margin = 0.04 * width
    x_low = -half_x + grip_width + outer_radius + margin
    x_high = half_x - outer_radius - margin
    lens_x = x_low + params["lens_offset_x"] * (x_high - x_low)
    # Large lenses on small bodies may cover the edge cuts; they are then centred vertically.
    free_y = max(half_y - outer_radius - 0.5 * edge, 0.0)
    lens_y = free_y * (2.0 * params["lens_offset_y"] - 1.0)

    length = params["lens_length"]
    front_radius = params["lens_taper"] * lens_radius
    mount_radius = 0.92 * lens_radius
    glass = 0.75 * front_radius
    # Profile in (radius, z) with z measured from the body's front face.
    corners = np.array(
        [
            (0.0, -_EMBED, 0.0),
            (mount_radius, -_EMBED, 0.0),
            (mount_radius, 0.15 * length, 0.0),
            (lens_radius, 0.15 * length, 0.0),
            (lens_radius, 0.35 * length, 0.0),
            (outer_radius, 0.35 * length, 0.0005),
            (outer_radius, 0.65 * length, 0.0005),
            (lens_radius, 0.65 * length, 0.0),
            (front_radius, length, 0.001),
            (glass, length, 0.0),
            (glass, length - 0.15 * glass, 0.0),
            (0.0, length - 0.15 * glass, 0.0),
        ]
    )
    lens = revolve(round_corners(corners[:, :2], corners[:, 2], samples=3))
    # Revolution is about +y; rotating +90 degrees about x turns +y into +z.
    parts.append(transformed(lens, rotation_about_x(0.5 * np.pi), (lens_x, lens_y, half_z)))

    if params["has_grip"]:
        grip_depth = min(params["grip_depth"], 0.7 * length)
        grip_half_y = 0.5 * params["grip_height_ratio"] * height
        # The grip reaches back past the body's rounded corner so no notch shows behind it.
        grip_back = corner + _EMBED
        grip_half_z = 0.5 * (grip_depth + grip_back)
        grip_radius = 0.45 * min(0.5 * grip_width, grip_half_z)
        grip = loft(
            [
                (
                    -grip_half_y,
                    0.5 * grip_width - 0.5 * grip_radius,
                    grip_half_z - 0.5 * grip_radius,
                    0.5 * grip_radius,
                ),
                (-grip_half_y + 0.5 * grip_radius, 0.5 * grip_width, grip_half_z, grip_radius),
                (grip_half_y - 0.5 * grip_radius, 0.5 * grip_width, grip_half_z, grip_radius),
                (
                    grip_half_y,
                    0.5 * grip_width - 0.5 * grip_radius,
                    grip_half_z - 0.5 * grip_radius,
                    0.5 * grip_radius,
                ),
            ]
        )
        centre = (-half_x + 0.5 * grip_width, 0.0, half_z - grip_back + grip_half_z)
        parts.append(transformed(grip, translation=centre))

    if params["has_bump"]:
        bump_half_x = 0.5 * params["bump_width_ratio"] * width
        bump_half_z = 0.5 * params["bump_depth_ratio"] * depth
        taper = params["bump_taper"]
        bump_radius = 0.3 * min(taper * bump_half_x, bump_half_z)
        bump = loft(
            [
                (-edge - _EMBED, bump_half_x, bump_half_z, bump_radius),
                (params["bump_height"], taper * bump_half_x, bump_half_z, bump_radius),
            ]
        )
        bump_x = float(np.clip(lens_x, -half_x + bump_half_x, half_x - bump_half_x))
        parts.append(transformed(bump, translation=(bump_x, half_y, 0.0)))
    return assemble(parts)
