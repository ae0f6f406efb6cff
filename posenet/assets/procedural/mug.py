"""Mugs: a closed, cylindrical or tapered shell open toward +y, with a handle toward -x.

The body is a surface of revolution about y: outer wall (linear taper between the bottom and
top radii, rounded bottom edge), a rounded rim, the inner wall ``wall_thickness`` further in,
and a flat inner bottom ``bottom_thickness`` above the outer one. The handle is a tube with an
elliptic cross-section swept along a path in the x-y plane at x < 0: two horizontal stubs that
start inside the wall and leave the body, joined by an outer bar ``handle_reach`` (top) and
``handle_reach * handle_bottom_reach_ratio`` (bottom) away from the body surface; rounding its
two corners gives shapes from a rounded "D" (roundness 0) to a "C" (roundness 1). Body and handle
are two watertight parts that overlap inside the wall.

Convention:
    The origin lies on the body's symmetry axis (the y axis), at mid height; the handle makes the
    bounding-box centre lie at x < 0. ``body_outer_radius``, the outer radius of the body's
    wider end, bounds the distance of every body point from the y axis (the rounded edges stay
    within it), so every surface point farther from the axis is a handle point.

=========================  ================  ===============================================
parameter                  range             meaning
=========================  ================  ===============================================
height                     0.075 .. 0.13     total height, m
body_outer_radius          0.032 .. 0.052    outer radius of the body's wider end, m
bottom_to_top_radius       0.8 .. 1.12       outer radius at the bottom / at the top
wall_thickness             0.003 .. 0.0065   wall thickness, m
bottom_thickness           0.005 .. 0.012    thickness of the bottom, m
bottom_fillet              0.002 .. 0.01     rounding of the bottom edge, m
handle_top                 0.7 .. 0.9        height of the upper attachment / height
handle_bottom              0.12 .. 0.4       height of the lower attachment / height
handle_reach               0.016 .. 0.038    gap between body and upper handle bar centre, m
handle_bottom_reach_ratio  0.55 .. 1.0       lower reach / handle_reach
handle_roundness           0.25 .. 1.0       corner rounding of the handle path
handle_half_thickness      0.003 .. 0.0055   in-plane semi-axis of the handle section, m
handle_width_ratio         1.0 .. 2.0        semi-axis along z / handle_half_thickness
=========================  ================  ===============================================

The attachment heights are clipped to leave the rim and the bottom rounding free, the handle
width so that its ends stay hidden inside the wall, and the reaches, the bar's slant and the
corner fillets so that the tube never folds over itself (roundness 0 is the tightest corner
that allows).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import trimesh

from posenet.assets.procedural.parameters import ParameterSpace
from posenet.assets.procedural.profiles import round_corners
from posenet.assets.procedural.solids import assemble, revolve, sweep_tube

__all__ = ["PARAMETERS", "build"]

PARAMETERS = ParameterSpace(
    ranges={
        "height": (0.075, 0.13),
        "body_outer_radius": (0.032, 0.052),
        "bottom_to_top_radius": (0.8, 1.12),
        "wall_thickness": (0.003, 0.0065),
        "bottom_thickness": (0.005, 0.012),
        "bottom_fillet": (0.002, 0.01),
        "handle_top": (0.7, 0.9),
        "handle_bottom": (0.12, 0.4),
        "handle_reach": (0.016, 0.038),
        "handle_bottom_reach_ratio": (0.55, 1.0),
        "handle_roundness": (0.25, 1.0),
        "handle_half_thickness": (0.003, 0.0055),
        "handle_width_ratio": (1.0, 2.0),
    },
)


def build(params: Mapping[str, float]) -> trimesh.Trimesh:
    """The mug mesh of a parameter set (see the table above), metres, y up, handle toward -x."""
    PARAMETERS.check(params, "mug")
    height = params["height"]
    ratio = params["bottom_to_top_radius"]
    top = params["body_outer_radius"] / max(ratio, 1.0)
    bottom = top * ratio
    wall = params["wall_thickness"]
    floor = params["bottom_thickness"]
    fillet = params["bottom_fillet"]

    def outer(y: float) -> float:
        return bottom + (top - bottom) * y / height

    corners = np.array(
        [
            (0.0, 0.0, 0.0),
            (bottom, 0.0, fillet),
            (top, height, 0.5 * wall),
            (top - wall, height, 0.5 * wall),
            (outer(floor) - wall, floor, 0.5 * fillet),
            (0.0, floor, 0.0),
        ]
    )
    body = revolve(round_corners(corners[:, :2], corners[:, 2], samples=5))

    half_thickness = params["handle_half_thickness"]
    margin = 1.2 * half_thickness
    y_top = min(params["handle_top"] * height, height - wall - margin)
    y_bottom = max(params["handle_bottom"] * height, fillet + margin)
    ends, limits = [], []
    for y in (y_top, y_bottom):
        # A stub end lies in the plane x = -depth; its section spans y +- half_thickness and
        # z +- half_width. It is hidden when depth exceeds the inner radius there and the
        # section's widest points stay inside the outer surface.
        span = (y - half_thickness, y + half_thickness)
        inner_max = max(outer(v) for v in span) - wall
        outer_min = min(outer(v) for v in span)
        limits.append(np.sqrt(outer_min**2 - (inner_max + 0.2 * wall) ** 2))
        ends.append(inner_max + 0.2 * wall)
    half_width = min(params["handle_width_ratio"] * half_thickness, 0.9 * min(limits))

    # The tube's inner side folds over itself where the path bends tighter than half_thickness.
    # A fillet of radius rho at a turn of angle a cuts rho * tan(a / 2) off each segment; the
    # reaches are raised and the bar's slant limited (turns up to about 117 degrees) so that
    # cuts of radius 1.15 * half_thickness fit between the stubs' straight parts.
    smallest_reach = 3.4 * half_thickness
    span = y_top - y_bottom
    bar_top = outer(y_top) + max(params["handle_reach"], smallest_reach)
    bar_bottom = outer(y_bottom) + params["handle_reach"] * params["handle_bottom_reach_ratio"]
    bar_bottom = float(np.clip(bar_bottom, bar_top - 0.5 * span, bar_top + 0.5 * span))
    bar_bottom = max(bar_bottom, outer(y_bottom) + smallest_reach)
    corners = np.array(
        [(-ends[0], y_top), (-bar_top, y_top), (-bar_bottom, y_bottom), (-ends[1], y_bottom)]
    )
    bar_length = float(np.linalg.norm(corners[2] - corners[1]))
    bar_direction = (corners[2] - corners[1]) / bar_length
    cuts = [0.0]
    # Travel directions: out along the upper stub, down the bar, back in along the lower stub.
    for incoming, outgoing, reach in (
        (np.array([-1.0, 0.0]), bar_direction, bar_top - outer(y_top)),
        (bar_direction, np.array([1.0, 0.0]), bar_bottom - outer(y_bottom)),
    ):
        turn = float(np.arccos(np.clip(incoming @ outgoing, -1.0, 1.0)))
        shortest = 1.15 * half_thickness * np.tan(0.5 * turn)
        # Keep the stubs straight until they are clear of the body so the caps stay in the wall,
        # and a straight middle on the bar: sections turn at the path's vertices, so two arcs
        # meeting head to head would cross there.
        longest = max(min(0.4 * bar_length, reach - margin), shortest)
        cuts.append(shortest + params["handle_roundness"] * (longest - shortest))
    cuts.append(0.0)
    path_2d = round_corners(corners, cuts, samples=8)
    path = np.column_stack([path_2d, np.zeros(len(path_2d))])
    handle = sweep_tube(path, (0.0, 0.0, 1.0), half_thickness, half_width, segments=12)
    return assemble([body, handle], center_axes="y")
