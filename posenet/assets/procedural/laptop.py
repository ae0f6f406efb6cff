"""Laptops: a base plate in the x-z plane and a lid hinged along x at the back edge.

Base and lid are closed rounded-corner plates with bevelled edges. The lid is built closed,
lying on the base, and opened by ``lid_angle`` about the hinge, a line parallel to x through
the middle of the lid's back edge (at the back edge of the base, z < 0). At 90 degrees the lid
stands vertical with the screen facing +z; larger angles tilt it backward. The assembly is
translated so that its bounding-box centre is the origin; the base stays parallel to the x-z
plane. Base and lid are two watertight parts that overlap slightly at the hinge.

=====================  ================  ===================================================
parameter              range             meaning
=====================  ================  ===================================================
width                  0.28 .. 0.40      size along x (hinge length), m
depth_ratio            0.62 .. 0.76      base size along z / width
base_thickness         0.012 .. 0.024    base thickness, m
lid_thickness          0.005 .. 0.011    lid thickness, m
lid_depth_ratio        0.92 .. 1.0       lid length / base depth
lid_angle              1.2217 .. 2.2689  opening angle between base and lid, rad (70-130 deg)
corner_radius          0.004 .. 0.02     rounding of the plates' corners seen from above, m
bevel_ratio            0.1 .. 0.4        edge bevel / plate thickness
=====================  ================  ===================================================
"""

from __future__ import annotations

from collections.abc import Mapping

import trimesh

from posenet.assets.procedural.parameters import ParameterSpace
from posenet.assets.procedural.solids import assemble, loft, rotation_about_x, transformed

__all__ = ["PARAMETERS", "build"]

PARAMETERS = ParameterSpace(
    ranges={
        "width": (0.28, 0.40),
        "depth_ratio": (0.62, 0.76),
        "base_thickness": (0.012, 0.024),
        "lid_thickness": (0.005, 0.011),
        "lid_depth_ratio": (0.92, 1.0),
        "lid_angle": (1.2217, 2.2689),
        "corner_radius": (0.004, 0.02),
        "bevel_ratio": (0.1, 0.4),
    },
)


def _plate(
    half_x: float, half_z: float, thickness: float, radius: float, bevel: float
) -> trimesh.Trimesh:
    """A plate from y = 0 to ``thickness`` whose bottom edge is chamfered by ``bevel``."""
    return loft(
        [
            (0.0, half_x - bevel, half_z - bevel, radius),
            (bevel, half_x, half_z, radius),
            (thickness - 0.25 * bevel, half_x, half_z, radius),
            (thickness, half_x - 0.25 * bevel, half_z - 0.25 * bevel, radius),
        ]
    )


def build(params: Mapping[str, float]) -> trimesh.Trimesh:
    """The laptop mesh of a parameter set (see the table above), metres, hinge along x."""
    PARAMETERS.check(params, "laptop")
    half_x = 0.5 * params["width"]
    depth = params["depth_ratio"] * params["width"]
    base_thickness = params["base_thickness"]
    lid_thickness = params["lid_thickness"]
    lid_depth = params["lid_depth_ratio"] * depth
    radius = params["corner_radius"]
    base = _plate(
        half_x, 0.5 * depth, base_thickness, radius, params["bevel_ratio"] * base_thickness
    )
    lid = _plate(
        half_x, 0.5 * lid_depth, lid_thickness, radius, params["bevel_ratio"] * lid_thickness
    )
    # Closed position: the lid lies on the base, flush with its back edge (z = -depth / 2).
    lid = transformed(lid, translation=(0.0, base_thickness, -0.5 * depth + 0.5 * lid_depth))
    hinge = (0.0, base_thickness + 0.5 * lid_thickness, -0.5 * depth + 0.5 * lid_thickness)
    # Rotating by -angle about +x lifts the lid's front edge (+z) upward.
    rotation = rotation_about_x(-params["lid_angle"])
    opened = transformed(lid, translation=[-c for c in hinge])
    opened = transformed(opened, rotation, translation=hinge)
    return assemble([base, opened])
