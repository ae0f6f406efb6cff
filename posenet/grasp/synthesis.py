"""Antipodal grasp synthesis on a mesh: 6-DOF grasps and 4-DOF top-down grasps, labelled.

Sampling (as Dex-Net's antipodal sampler, batched): surface points are drawn uniformly (seeded);
from each point p1 a ray goes into the object along a direction inside the friction cone around
the inward normal; the opposite contact p2 is an exit of that ray from the surface (one of the
exits within the maximum opening, drawn at random, so that a thin wall gives a pinch and a
whole body an enveloping grasp). The grasp centre is the midpoint, the closing axis p1 -> p2,
the width the contact distance plus a margin on each side (capped at the maximum opening); the
approach direction is drawn uniformly about the closing axis (6-DOF) or is ``-up`` (top-down:
three translations and a rotation about the vertical), and the depth is drawn from ``depths``
among those at which the gripper clears the object behind the contacts and the support plane
(all of them when none does). Every candidate is then labelled at its final pose
(:func:`posenet.grasp.labelling.label_grasps`): re-cast contacts, ``mu_min``, collisions with the
object and the support plane, emptiness.

Why the depth draw looks at the object: the depth is how far the fingertips reach past the
closing line (:mod:`posenet.grasp.gripper`), so with fingers of fixed length the palm sits
``finger_length - depth`` behind the contacts, and the deepest grasps bring it closest. (In
GraspNet-1Billion's gripper the palm stays 2 cm behind the grasp point and the fingers grow with
the depth, so its depths 1-4 cm never move the palm toward the object.) Drawn blindly from
1-4 cm, a 4 cm depth leaves the Franka palm 5 mm behind the contacts, inside almost every
object: on a 4 x 6 x 3 cm box 98% of those candidates and 81% of the 3 cm ones collided.

Convention:
    Object frame, metres; ``up`` is the object frame's vertical (y in posenet's canonical frames).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence

import numpy as np
import trimesh

from posenet.assets.model import ObjectModel
from posenet.grasp.collision import SupportPlane, collides_plane, palm_reach
from posenet.grasp.grasps import Grasps, grasp_frames
from posenet.grasp.gripper import ParallelJawGripper
from posenet.grasp.labelling import EMPTY_THRESHOLD, label_grasps
from posenet.grasp.target import GraspTarget, as_grasp_target

__all__ = ["MODES", "synthesize_grasps"]

MODES = ("6dof", "topdown")
_DEFAULT_DEPTHS = (0.01, 0.02, 0.03, 0.04)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _perpendicular(v: np.ndarray) -> np.ndarray:
    helper = np.zeros_like(v)
    helper[np.arange(v.shape[0]), np.argmin(np.abs(v), axis=1)] = 1.0
    return _unit(np.cross(v, helper))


def _cone_directions(axes: np.ndarray, half_angle: float, rng: np.random.Generator) -> np.ndarray:
    # Uniform over the cone's solid angle: cos(angle) uniform in [cos(half_angle), 1].
    cos = rng.uniform(math.cos(half_angle), 1.0, axes.shape[0])
    sin = np.sqrt(np.clip(1.0 - cos**2, 0.0, None))
    azimuth = rng.uniform(0.0, 2.0 * math.pi, axes.shape[0])
    u = _perpendicular(axes)
    w = np.cross(axes, u)
    return _unit(
        cos[:, None] * axes
        + sin[:, None] * (np.cos(azimuth)[:, None] * u + np.sin(azimuth)[:, None] * w)
    )


def _horizontal_directions(
    axes: np.ndarray, up: np.ndarray, half_angle: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    # Directions perpendicular to up within half_angle of axes; d = cos(phi) h + sin(phi) (up x h)
    # makes axes . d = |h| cos(phi), so |phi| <= arccos(cos(half_angle) / |h|).
    h = axes - (axes @ up)[:, None] * up
    length = np.linalg.norm(h, axis=1)
    reachable = length > math.cos(half_angle) + 1e-9
    h, length = h[reachable], length[reachable]
    h = h / length[:, None]
    phi_max = np.arccos(np.clip(math.cos(half_angle) / length, -1.0, 1.0))
    phi = rng.uniform(-1.0, 1.0, h.shape[0]) * phi_max
    side = np.cross(up, h)
    return _unit(np.cos(phi)[:, None] * h + np.sin(phi)[:, None] * side), reachable


def _pick_exits(
    hits, count: int, min_chord: float, max_chord: float, offset: float, rng: np.random.Generator
):
    chord = hits.distance - offset
    valid = ~hits.entering & (chord > min_chord) & (chord <= max_chord)
    ray, chord = hits.ray[valid], chord[valid]
    per_ray = np.bincount(ray, minlength=count)
    starts = np.concatenate([[0], np.cumsum(per_ray)[:-1]])
    has = per_ray > 0
    choice = starts[has] + np.floor(rng.uniform(0.0, 1.0, int(has.sum())) * per_ray[has]).astype(
        np.int64
    )
    return np.flatnonzero(has), chord[choice]


def _draw_depths(
    target: GraspTarget,
    poses: np.ndarray,
    widths: np.ndarray,
    depth_values: np.ndarray,
    gripper: ParallelJawGripper,
    plane: SupportPlane | None,
    rng: np.random.Generator,
) -> np.ndarray:
    # Uniform among the depths whose palm clears the object's reach behind the closing line and
    # whose boxes stay above the plane; failing that, among those that clear the object; failing
    # that, the shallowest depth, which keeps the palm farthest back (the labels then record the
    # collision).
    count = poses.shape[0]
    if gripper.palm_depth is None:
        reach = palm_reach(target, poses, widths, gripper)
        # The dense sample falls short of the true reach (a box's corner) by up to about its
        # spacing; keep that much more room so that the exact check agrees.
        room = gripper.finger_length - reach - target.point_spacing
        clear_object = depth_values[None, :] < room[:, None]
    else:
        clear_object = np.ones((count, depth_values.size), bool)
    clear = clear_object.copy()
    if plane is not None:
        for k, depth in enumerate(depth_values):
            clear[:, k] &= ~collides_plane(poses, widths, np.full(count, depth), gripper, plane)
    shallowest = np.broadcast_to(depth_values == depth_values.min(), clear.shape)
    for fallback in (clear_object, shallowest):
        none = ~clear.any(axis=1)
        clear[none] = fallback[none]
    rank = np.floor(rng.uniform(0.0, 1.0, count) * clear.sum(axis=1))
    pick = np.argmax(np.cumsum(clear, axis=1) > rank[:, None], axis=1)
    return depth_values[pick]


def synthesize_grasps(
    model: ObjectModel | trimesh.Trimesh | GraspTarget,
    num_candidates: int = 1000,
    mode: str = "6dof",
    gripper: ParallelJawGripper | str | dict | None = None,
    seed: int = 0,
    cone_friction: float = 0.5,
    depths: Sequence[float] = _DEFAULT_DEPTHS,
    opening_margin: float = 0.01,
    up: Sequence[float] = (0.0, 1.0, 0.0),
    plane: SupportPlane | str | None = "below",
    collision: str = "fast",
    empty_threshold: int = EMPTY_THRESHOLD,
    max_rounds: int = 8,
) -> Grasps:
    """Sample ``num_candidates`` antipodal grasps on a mesh and label them.

    Args:
        model: the object (mesh in the object frame, metres, faces oriented outward).
        num_candidates: how many labelled candidates to return.
        mode: ``"6dof"`` (approach drawn about the closing axis) or ``"topdown"`` (approach
            ``-up``, closing axis horizontal).
        gripper: the gripper (preset name, field mapping or instance; None: Franka-like default).
        seed: seed of every random draw; the same seed gives the same grasps.
        cone_friction: the sampling cone's half-angle is ``arctan(cone_friction)``; the labels do
            not depend on it.
        depths: depths to draw from, metres; each below ``gripper.finger_length`` when the
            fingers have a fixed length. Each candidate draws among the depths at which the
            palm clears the object's dense sample behind the contacts and no box reaches below
            ``plane``, or among all of them when none does.
        opening_margin: free space left between each finger and its contact, metres.
        up: the object frame's vertical (top-down approach and the default support plane).
        plane: the support plane for the collision labels: ``"below"`` (the plane normal to
            ``up`` touching the object's lowest point), a :class:`SupportPlane`, or None.
        collision: ``"fast"`` or ``"exact"`` collision labels.
        empty_threshold: emptiness threshold (dense surface points between the fingers).
        max_rounds: sampling rounds before giving up on reaching ``num_candidates``.

    Returns:
        labelled grasps in the object frame, at most ``num_candidates`` (fewer, with a warning,
        when the object offers too few antipodal pairs within the maximum opening).

    Raises:
        ValueError: bad arguments or an empty mesh.
    """
    target = as_grasp_target(model)
    gripper = ParallelJawGripper.from_config(gripper)
    if (
        isinstance(num_candidates, bool)
        or not isinstance(num_candidates, int)
        or num_candidates < 1
    ):
        raise ValueError(f"num_candidates: expected a positive integer, got {num_candidates!r}")
    if mode not in MODES:
        raise ValueError(f"mode: unknown {mode!r}; expected one of {list(MODES)}")
    if not (math.isfinite(cone_friction) and cone_friction > 0):
        raise ValueError(
            f"cone_friction: expected a positive friction coefficient, got {cone_friction!r}"
        )
    depth_values = np.asarray(depths, dtype=np.float64).reshape(-1)
    if depth_values.size == 0 or not np.all(np.isfinite(depth_values)) or np.any(depth_values <= 0):
        raise ValueError(f"depths: expected positive depths in metres, got {list(depths)!r}")
    if gripper.palm_depth is None and np.any(depth_values >= gripper.finger_length):
        raise ValueError(
            f"depths: expected depths below the finger length {gripper.finger_length} m, "
            f"got {depth_values.tolist()}"
        )
    if not (math.isfinite(opening_margin) and 0 <= opening_margin < 0.5 * gripper.max_width):
        raise ValueError(
            f"opening_margin: expected a length in [0, max_width / 2), got {opening_margin!r}"
        )
    up_vector = np.asarray(up, dtype=np.float64)
    if (
        up_vector.shape != (3,)
        or not np.all(np.isfinite(up_vector))
        or np.linalg.norm(up_vector) < 1e-9
    ):
        raise ValueError(f"up: expected a finite non-zero 3-vector, got {up!r}")
    up_vector = up_vector / np.linalg.norm(up_vector)
    if isinstance(plane, str):
        if plane != "below":
            raise ValueError(f"plane: unknown {plane!r}; expected 'below', a SupportPlane or None")
        plane = SupportPlane.below(target.mesh, up_vector)
    if isinstance(max_rounds, bool) or not isinstance(max_rounds, int) or max_rounds < 1:
        raise ValueError(f"max_rounds: expected a positive integer, got {max_rounds!r}")

    rng = np.random.default_rng(seed)
    half_angle = math.atan(cone_friction)
    offset = 1e-6 * max(target.extent, 1e-3)
    parts: list[np.ndarray] = []
    widths_parts: list[np.ndarray] = []
    depth_parts: list[np.ndarray] = []
    found = 0
    rate = 0.5
    for _ in range(max_rounds):
        needed = num_candidates - found
        if needed <= 0:
            break
        count = int(
            min(max(64, math.ceil(1.3 * needed / max(rate, 0.02))), 20 * num_candidates + 64)
        )
        points, faces = trimesh.sample.sample_surface(
            target.mesh, count, seed=int(rng.integers(2**31))
        )
        points = np.asarray(points, dtype=np.float64)
        inward = -np.asarray(target.mesh.face_normals[faces], dtype=np.float64)
        if mode == "6dof":
            directions = _cone_directions(inward, half_angle, rng)
        else:
            directions, reachable = _horizontal_directions(inward, up_vector, half_angle, rng)
            points = points[reachable]
        origins = points - offset * directions
        hits = target.raycaster.all_hits(
            origins, directions, max_distance=gripper.max_width + 2 * offset
        )
        rays, chords = _pick_exits(
            hits, points.shape[0], 2 * offset, gripper.max_width, offset, rng
        )
        rate = max(len(rays) / count, 0.0)
        if len(rays) == 0:
            continue
        p1 = points[rays]
        closing = directions[rays]
        p2 = p1 + chords[:, None] * closing
        centers = 0.5 * (p1 + p2)
        if mode == "6dof":
            angle = rng.uniform(0.0, 2.0 * math.pi, len(rays))
            u = _perpendicular(closing)
            approach = np.cos(angle)[:, None] * u + np.sin(angle)[:, None] * np.cross(closing, u)
        else:
            approach = np.broadcast_to(-up_vector, closing.shape)
        poses = grasp_frames(centers, approach, closing)
        widths = np.minimum(chords + 2 * opening_margin, gripper.max_width)
        parts.append(poses)
        widths_parts.append(widths)
        depth_parts.append(_draw_depths(target, poses, widths, depth_values, gripper, plane, rng))
        found += len(rays)
    if found == 0:
        warnings.warn(
            f"synthesize_grasps: no antipodal pair of {target.name} fits the gripper's "
            f"{gripper.max_width} m opening",
            stacklevel=2,
        )
        return Grasps.empty_batch(gripper)
    if found < num_candidates:
        warnings.warn(
            f"synthesize_grasps: found {found} of {num_candidates} candidates on {target.name} "
            f"in {max_rounds} rounds",
            stacklevel=2,
        )
    keep = slice(0, min(found, num_candidates))
    grasps = Grasps(
        poses=np.concatenate(parts)[keep],
        widths=np.concatenate(widths_parts)[keep],
        depths=np.concatenate(depth_parts)[keep],
        gripper=gripper,
    )
    return label_grasps(
        target, grasps, gripper, plane=plane, collision=collision, empty_threshold=empty_threshold
    )
