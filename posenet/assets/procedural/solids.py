"""Closed triangle meshes for procedural shapes: revolved profiles, swept tubes and lofts.

Every builder returns a watertight :class:`trimesh.Trimesh` whose faces are wound so that the
normals point outward (positive signed volume). Vertices are generated with their connectivity,
so meshes are built with ``process=False``: trimesh must not merge vertices, which would fuse
touching parts of an assembly into non-manifold edges.

Convention:
    Units are metres. Revolution is about the +y axis; lofts stack outlines in x-z planes along
    +y. Other axes are reached by transforming the result (:func:`transformed`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import trimesh

from posenet.assets.procedural.profiles import check_revolution_profile

__all__ = [
    "assemble",
    "loft",
    "revolve",
    "rotation_about_x",
    "rounded_rectangle",
    "sweep_tube",
    "transformed",
]


def _closed_mesh(vertices: np.ndarray, faces: np.ndarray) -> trimesh.Trimesh:
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    # The ring ordering fixes the winding up to one global flip; pick the outward one.
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def _fan(center: int, ring: np.ndarray) -> np.ndarray:
    """Triangles joining a centre vertex to a closed ring, (n, 3)."""
    return np.stack([np.full_like(ring, center), np.roll(ring, -1), ring], axis=1)


def _stack_rings(rings: np.ndarray, start_cap: np.ndarray, end_cap: np.ndarray) -> trimesh.Trimesh:
    """A closed tube through ``rings`` (L, n, 3) with fan caps at the points ``start_cap`` and
    ``end_cap`` (3,)."""
    count, size = rings.shape[:2]
    vertices = np.concatenate([rings.reshape(-1, 3), start_cap[None], end_cap[None]], axis=0)
    index = np.arange(count * size).reshape(count, size)
    # Two triangles per quad between consecutive rings.
    a, b = index[:-1], index[1:]
    a_next, b_next = np.roll(a, -1, axis=1), np.roll(b, -1, axis=1)
    bands = np.concatenate(
        [np.stack([a, a_next, b_next], axis=-1), np.stack([a, b_next, b], axis=-1)], axis=1
    ).reshape(-1, 3)
    faces = [bands, _fan(count * size, index[0]), _fan(count * size + 1, index[-1])[:, ::-1]]
    return _closed_mesh(vertices, np.concatenate(faces, axis=0))


def revolve(profile: np.ndarray, segments: int = 40) -> trimesh.Trimesh:
    """Revolve a ``(radius, height)`` profile about the y axis into a closed surface.

    Args:
        profile: points from one axis point to another, shape (M, 2), M >= 3 (see
            :func:`~posenet.assets.procedural.profiles.check_revolution_profile`).
        segments: points per ring, >= 3; a multiple of 4 keeps the x and z extents equal.

    Returns:
        a watertight mesh with ``2 * segments * (M - 2)`` faces.

    Convention:
        Ring point ``k`` of profile point ``(r, h)`` is ``(r cos a, h, r sin a)`` with
        ``a = 2 pi k / segments``.
    """
    check_revolution_profile(profile)
    if segments < 3:
        raise ValueError(f"segments: expected >= 3, got {segments}")
    p = np.asarray(profile, dtype=np.float64)
    angle = 2.0 * np.pi * np.arange(segments) / segments
    # cos/sin of the quarter turns are not exactly 0 and 1 in floating point; snapping them keeps
    # the extents exactly symmetric about the axis.
    cos, sin = np.round(np.cos(angle), 15), np.round(np.sin(angle), 15)
    radius, height = p[1:-1, 0:1], p[1:-1, 1:2]
    rings = np.stack(
        [radius * cos[None], np.broadcast_to(height, (len(radius), segments)), radius * sin[None]],
        axis=-1,
    )
    return _stack_rings(rings, np.array([0.0, p[0, 1], 0.0]), np.array([0.0, p[-1, 1], 0.0]))


def sweep_tube(
    path: np.ndarray,
    binormal: Sequence[float],
    half_thickness: float,
    half_width: float,
    segments: int = 12,
) -> trimesh.Trimesh:
    """Sweep an elliptic cross-section along a planar path into a closed tube with flat caps.

    Args:
        path: centre line, shape (K, 3), K >= 2, lying in a plane normal to ``binormal``.
        binormal: unit normal of the path's plane, shape (3,).
        half_thickness: semi-axis of the ellipse in the path's plane, metres.
        half_width: semi-axis of the ellipse along ``binormal``, metres.
        segments: points per cross-section, >= 3.

    Returns:
        a watertight mesh; each cross-section is perpendicular to the mean direction of its
        two neighbouring path segments, so the caps are perpendicular to the end segments.
    """
    line = np.asarray(path, dtype=np.float64)
    b = np.asarray(binormal, dtype=np.float64)
    if line.ndim != 2 or line.shape[1] != 3 or len(line) < 2:
        raise ValueError(f"path: expected shape (K, 3) with K >= 2, got {line.shape}")
    if b.shape != (3,) or abs(np.linalg.norm(b) - 1.0) > 1e-9:
        raise ValueError(f"binormal: expected a unit vector of shape (3,), got {b.tolist()}")
    if not (half_thickness > 0 and half_width > 0):
        raise ValueError(
            "half_thickness, half_width: expected positive sizes, "
            f"got {half_thickness}, {half_width}"
        )
    if segments < 3:
        raise ValueError(f"segments: expected >= 3, got {segments}")
    steps = np.diff(line, axis=0)
    lengths = np.linalg.norm(steps, axis=1)
    if np.any(lengths <= 1e-12):
        raise ValueError(f"path: consecutive points coincide at index {int(np.argmin(lengths))}")
    if np.max(np.abs(steps @ b)) > 1e-9 * max(float(lengths.max()), 1.0):
        raise ValueError("path: expected a planar path normal to binormal")
    units = steps / lengths[:, None]
    tangent = np.concatenate([units[:1], units[:-1] + units[1:], units[-1:]], axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    normal = np.cross(b, tangent)
    angle = 2.0 * np.pi * np.arange(segments) / segments
    rings = (
        line[:, None, :]
        + half_thickness * np.cos(angle)[None, :, None] * normal[:, None, :]
        + half_width * np.sin(angle)[None, :, None] * b[None, None, :]
    )
    return _stack_rings(rings, line[0], line[-1])


def rounded_rectangle(
    half_x: float, half_z: float, corner_radius: float, corner_samples: int = 5
) -> np.ndarray:
    """Outline of a rectangle with circular corners in the x-z plane, shape
    (4 * corner_samples, 2) as ``(x, z)``, turning from +x toward +z (positive signed area in
    ``(x, z)``; clockwise when seen from +y).

    Args:
        half_x, half_z: half sizes, metres.
        corner_radius: radius of the corner arcs, ``0 < corner_radius < min(half_x, half_z)``.
        corner_samples: points per quarter arc, >= 2.
    """
    if not 0 < corner_radius < min(half_x, half_z):
        raise ValueError(
            f"corner_radius: expected 0 < radius < min(half_x, half_z) = {min(half_x, half_z)}, "
            f"got {corner_radius}"
        )
    if corner_samples < 2:
        raise ValueError(f"corner_samples: expected >= 2, got {corner_samples}")
    centres = np.array(
        [
            [half_x - corner_radius, half_z - corner_radius],
            [-(half_x - corner_radius), half_z - corner_radius],
            [-(half_x - corner_radius), -(half_z - corner_radius)],
            [half_x - corner_radius, -(half_z - corner_radius)],
        ]
    )
    outline = []
    for k, centre in enumerate(centres):
        angle = 0.5 * np.pi * (k + np.linspace(0.0, 1.0, corner_samples))
        outline.append(centre + corner_radius * np.stack([np.cos(angle), np.sin(angle)], axis=1))
    return np.concatenate(outline, axis=0)


def loft(
    layers: Sequence[tuple[float, float, float, float]],
    corner_samples: int = 5,
) -> trimesh.Trimesh:
    """Stack rounded-rectangle outlines along +y into a closed solid (chamfers, bevels, tapers).

    Args:
        layers: ``(y, half_x, half_z, corner_radius)`` per outline, y strictly increasing,
            at least two layers.
        corner_samples: points per quarter arc of each outline.

    Returns:
        a watertight mesh, centred on the y axis; the end outlines are closed by fans around
        their centres, which is valid because rounded rectangles are convex.
    """
    if len(layers) < 2:
        raise ValueError(f"layers: expected at least 2 outlines, got {len(layers)}")
    ys = np.array([layer[0] for layer in layers], dtype=np.float64)
    if np.any(np.diff(ys) <= 0):
        raise ValueError(f"layers: expected strictly increasing y, got {ys.tolist()}")
    rings = []
    for y, half_x, half_z, radius in layers:
        xz = rounded_rectangle(half_x, half_z, radius, corner_samples)
        rings.append(np.stack([xz[:, 0], np.full(len(xz), y), xz[:, 1]], axis=1))
    return _stack_rings(np.stack(rings), np.array([0.0, ys[0], 0.0]), np.array([0.0, ys[-1], 0.0]))


def rotation_about_x(angle: float) -> np.ndarray:
    """The 3x3 rotation by ``angle`` radians about +x (right-handed, column vectors)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def transformed(
    mesh: trimesh.Trimesh,
    rotation: np.ndarray | None = None,
    translation: Sequence[float] = (0.0, 0.0, 0.0),
) -> trimesh.Trimesh:
    """A copy of ``mesh`` with vertices mapped by ``p -> rotation @ p + translation``."""
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    if rotation is not None:
        vertices = vertices @ np.asarray(rotation, dtype=np.float64).T
    vertices = vertices + np.asarray(translation, dtype=np.float64)
    return trimesh.Trimesh(vertices=vertices, faces=np.array(mesh.faces), process=False)


def assemble(parts: Sequence[trimesh.Trimesh], center_axes: str = "xyz") -> trimesh.Trimesh:
    """Concatenate closed parts into one mesh without merging their vertices.

    Args:
        parts: watertight meshes; they may overlap.
        center_axes: the axes (any of ``"x"``, ``"y"``, ``"z"``) along which the result is
            translated so that its bounding-box centre is 0; ``""`` keeps the parts in place.

    Returns:
        one mesh whose connected components are the parts.
    """
    if len(parts) == 0:
        raise ValueError("parts: expected at least one mesh, got none")
    if set(center_axes) - set("xyz"):
        raise ValueError(f"center_axes: expected letters from 'xyz', got {center_axes!r}")
    vertices, faces, offset = [], [], 0
    for part in parts:
        vertices.append(np.asarray(part.vertices, dtype=np.float64))
        faces.append(np.asarray(part.faces) + offset)
        offset += len(part.vertices)
    stacked = np.concatenate(vertices, axis=0)
    shift = 0.5 * (stacked.min(axis=0) + stacked.max(axis=0))
    keep = np.array([axis not in center_axes for axis in "xyz"])
    shift[keep] = 0.0
    stacked = stacked - shift
    return trimesh.Trimesh(vertices=stacked, faces=np.concatenate(faces, axis=0), process=False)
