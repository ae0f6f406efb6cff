"""Collisions of a parallel-jaw gripper with the object and with a support plane.

Two checks of the gripper's three boxes (:meth:`ParallelJawGripper.box_bounds`):

- :func:`collides_exact`: python-fcl through trimesh's CollisionManager. fcl reports surfaces that
  intersect; a box entirely inside a non-convex mesh crosses no surface, so for watertight meshes
  a box whose centre lies inside the mesh (ray parity) also counts. The support plane is a large
  box (side ``max(1 m, 4 x object extent)``, 10 cm thick) whose top face is the plane.
- :func:`collides_fast`: batched in torch for thousands of candidates. A box collides with the
  object when it holds a point of the target's dense surface sample, or when its centre is
  inside the object as judged by the nearest sample point's outward normal; it collides with the
  plane when one of its corners is below the plane (exact for a half-space). The approximation:
  a box crossing the surface in a patch smaller than the sample spacing can be missed, and near
  thin or concave features the nearest-normal inside test can err; the tests measure its
  agreement with the exact check.

:func:`points_between_fingers` counts the dense sample points in the closing region, for
GraspNet's emptiness rule (fewer than 10 points: the grasp holds nothing).

Convention (touching is not colliding):
    A box that only touches the object or the plane, within ``CONTACT_TOLERANCE`` (0.1 mm), is
    free: both checks shrink every box by that much on each side. A finger closed onto the surface
    (opening = contact distance, inner face on the contacts) or a palm resting on the table is a
    contact, not a penetration; fcl on its own reports touching surfaces as a collision, and the
    point test would flip on the float32 rounding of points lying on a finger's inner face.
    GraspNet-1Billion's point masks are strict inequalities on the box bounds for the same
    reason. Synthesized grasps open ``opening_margin`` wider than their contacts, so the
    tolerance matters for grasps given at the contact width.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import trimesh
from torch import Tensor

from posenet.grasp.gripper import ParallelJawGripper, box_corners
from posenet.grasp.target import GraspTarget

__all__ = [
    "CONTACT_TOLERANCE",
    "GripperCollisions",
    "SupportPlane",
    "collides_exact",
    "collides_fast",
    "collides_plane",
    "palm_reach",
    "points_between_fingers",
]

CONTACT_TOLERANCE = 1e-4
"""Penetration depth below which a gripper box touches rather than collides, metres."""

# Grasps per chunk of the point tests: as many as keep (points x grasps) near 2 million.
_CHUNK_ELEMENTS = 2_000_000


@dataclass(frozen=True)
class SupportPlane:
    """A support plane (a table): free space on the side its normal points to.

    Attributes:
        normal: unit normal pointing away from the support (up), shape (3,).
        offset: the plane is ``normal . x = offset``; points with ``normal . x < offset`` are
            inside the support.
    """

    normal: tuple[float, float, float]
    offset: float

    def __post_init__(self) -> None:
        normal = np.asarray(self.normal, dtype=np.float64)
        if normal.shape != (3,) or not np.all(np.isfinite(normal)):
            raise ValueError(f"normal: expected 3 finite numbers, got {self.normal!r}")
        length = float(np.linalg.norm(normal))
        if length < 1e-9:
            raise ValueError(f"normal: expected a non-zero direction, got {self.normal!r}")
        if not np.isfinite(self.offset):
            raise ValueError(f"offset: expected a finite number, got {self.offset!r}")
        object.__setattr__(self, "normal", tuple(float(v) for v in normal / length))
        object.__setattr__(self, "offset", float(self.offset) / length)

    @classmethod
    def from_point_normal(cls, point, normal) -> SupportPlane:
        """The plane through ``point`` (3,) with upward ``normal`` (3,)."""
        point = np.asarray(point, dtype=np.float64)
        if point.shape != (3,) or not np.all(np.isfinite(point)):
            raise ValueError(f"point: expected 3 finite numbers, got {point!r}")
        n = np.asarray(normal, dtype=np.float64)
        if n.shape != (3,) or not np.all(np.isfinite(n)) or np.linalg.norm(n) < 1e-9:
            raise ValueError(f"normal: expected a finite non-zero 3-vector, got {normal!r}")
        n = n / np.linalg.norm(n)
        return cls(tuple(n), float(n @ point))

    @classmethod
    def below(cls, points: np.ndarray | trimesh.Trimesh, up=(0.0, 1.0, 0.0)) -> SupportPlane:
        """The plane with normal ``up`` touching the lowest of ``points`` (or mesh vertices).

        Convention:
            posenet's canonical frames have y up, so the default rests the object on y = min y.
        """
        vertices = points.vertices if isinstance(points, trimesh.Trimesh) else points
        vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
        if vertices.shape[0] == 0:
            raise ValueError("points: expected at least one point, got none")
        up = np.asarray(up, dtype=np.float64)
        if up.shape != (3,) or not np.all(np.isfinite(up)) or np.linalg.norm(up) < 1e-9:
            raise ValueError(f"up: expected a finite non-zero 3-vector, got {up!r}")
        up = up / np.linalg.norm(up)
        return cls(tuple(up), float((vertices @ up).min()))

    def transformed(self, T: np.ndarray) -> SupportPlane:
        """The same plane in another frame; ``T`` (4, 4) maps this frame to the other."""
        T = np.asarray(T, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError(f"T: expected a finite 4x4 transform, got shape {T.shape}")
        normal = T[:3, :3] @ np.asarray(self.normal)
        return SupportPlane(tuple(normal), self.offset + float(normal @ T[:3, 3]))

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Height of points (..., 3) above the plane (negative inside the support), (...)."""
        return np.asarray(points, dtype=np.float64) @ np.asarray(self.normal) - self.offset


@dataclass(frozen=True)
class GripperCollisions:
    """Collision flags of G grasps.

    Attributes:
        object: the gripper intersects the object, (G,) bool.
        plane: the gripper intersects the support plane, (G,) bool (all False without a plane).
        points_between: dense surface points between the fingers, (G,) int64; the fast check
            counts them in the same pass (see :func:`points_between_fingers`), the exact check
            leaves None.
    """

    object: np.ndarray
    plane: np.ndarray
    points_between: np.ndarray | None = None


def _check_grasp_arrays(poses, widths, depths) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise ValueError(f"poses: expected shape (G, 4, 4), got {poses.shape}")
    count = poses.shape[0]
    widths = np.asarray(widths, dtype=np.float64)
    depths = np.asarray(depths, dtype=np.float64)
    for name, a in (("widths", widths), ("depths", depths)):
        if a.shape != (count,):
            raise ValueError(f"{name}: expected shape ({count},), got {a.shape}")
    for name, a in (("poses", poses), ("widths", widths), ("depths", depths)):
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name}: contains NaN or infinite values")
    return poses, widths, depths


def _bounds(
    gripper: ParallelJawGripper, widths: np.ndarray, depths: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    lower, upper = gripper.box_bounds(torch.as_tensor(widths), torch.as_tensor(depths))
    return lower.numpy(), upper.numpy()


def _plane_collisions(
    poses: np.ndarray, lower: np.ndarray, upper: np.ndarray, plane: SupportPlane | None
) -> np.ndarray:
    if plane is None:
        return np.zeros(poses.shape[0], bool)
    lower, upper = lower + CONTACT_TOLERANCE, upper - CONTACT_TOLERANCE
    corners = box_corners(lower, upper).reshape(poses.shape[0], -1, 3)
    world = np.einsum("gij,gkj->gki", poses[:, :3, :3], corners) + poses[:, None, :3, 3]
    return (plane.signed_distance(world) < 0).any(axis=1)


def _local_point_chunks(target: GraspTarget, poses: np.ndarray):
    # Yields (grasp slice, dense points in those grasps' frames (P, C, 3), float32), chunked so
    # that few large tensor operations run (each one synchronises torch's threads) in bounded
    # memory.
    points = torch.as_tensor(target.points, dtype=torch.float32)
    rotations = torch.as_tensor(poses[:, :3, :3], dtype=torch.float32)
    offsets = torch.einsum(
        "gk,gkj->gj", torch.as_tensor(poses[:, :3, 3], dtype=torch.float32), rotations
    )
    chunk = int(np.clip(_CHUNK_ELEMENTS // max(len(points), 1), 16, 1024))
    for start in range(0, poses.shape[0], chunk):
        g = slice(start, min(start + chunk, poses.shape[0]))
        count = g.stop - g.start
        # R^T (p - t) for every point and grasp of the chunk as one matrix product.
        local = (points @ rotations[g].permute(1, 0, 2).reshape(3, 3 * count)).reshape(
            -1, count, 3
        ) - offsets[g]
        yield g, local


def _point_tests(
    target: GraspTarget,
    poses: np.ndarray,
    widths: np.ndarray,
    depths: np.ndarray,
    gripper: ParallelJawGripper,
    margin: float,
) -> tuple[np.ndarray, np.ndarray]:
    # Per grasp: does any dense sample point lie in a gripper box, and how many lie between the
    # fingers. The boxes are tested per axis, using that both fingers and the closing region share
    # their x and z ranges and mirror each other in y (true by construction of box_bounds); this
    # is four times cheaper than testing three boxes and a region separately.
    lower, upper = gripper.box_bounds(torch.as_tensor(widths), torch.as_tensor(depths))
    grow = margin - CONTACT_TOLERANCE
    finger_x0, finger_x1 = lower[:, 0, 0] - grow, upper[:, 0, 0] + grow
    finger_z = upper[:, 0, 2] + grow
    inner_y, outer_y = lower[:, 1, 1], upper[:, 1, 1] + grow
    palm_x0, palm_x1 = lower[:, 2, 0] - grow, upper[:, 2, 0] + grow
    palm_y, palm_z = upper[:, 2, 1] + grow, upper[:, 2, 2] + grow
    region_x0, region_x1, region_z = lower[:, 0, 0], upper[:, 0, 0], upper[:, 0, 2]
    hit = torch.zeros(poses.shape[0], dtype=torch.bool)
    between = torch.zeros(poses.shape[0], dtype=torch.int64)
    for g, local in _local_point_chunks(target, poses):

        def row(values: Tensor, g: Tensor = g) -> Tensor:
            return values[g].to(torch.float32)

        x, y, z = local.unbind(-1)
        ay, az = y.abs(), z.abs()
        in_region = (
            (x > row(region_x0)) & (x < row(region_x1)) & (az < row(region_z)) & (ay < row(inner_y))
        )
        between[g] = in_region.sum(0)
        finger = (x > row(finger_x0)) & (x < row(finger_x1)) & (az < row(finger_z))
        finger &= (ay > row(inner_y) - grow) & (ay < row(outer_y))
        palm = (x > row(palm_x0)) & (x < row(palm_x1)) & (ay < row(palm_y)) & (az < row(palm_z))
        hit[g] = (finger | palm).any(0)
    return hit.numpy(), between.numpy()


def collides_fast(
    target: GraspTarget,
    poses: np.ndarray,
    widths: np.ndarray,
    depths: np.ndarray,
    gripper: ParallelJawGripper,
    plane: SupportPlane | None = None,
    margin: float = 0.0,
) -> GripperCollisions:
    """Batched approximate collision check of G grasps (see the module docstring).

    Args:
        target: the object, in the frame of the poses.
        poses: grasp poses, (G, 4, 4).
        widths: openings, (G,).
        depths: depths, (G,).
        gripper: the gripper.
        plane: support plane in the frame of the poses, or None.
        margin: grow every box by this much on each side, metres (a safety distance).

    Returns:
        the collision flags and the counts of points between the fingers (without the margin).
    """
    poses, widths, depths = _check_grasp_arrays(poses, widths, depths)
    if not np.isfinite(margin) or margin < 0:
        raise ValueError(f"margin: expected a finite length >= 0, got {margin!r}")
    hit_object, between = _point_tests(target, poses, widths, depths, gripper, margin)
    lower, upper = _bounds(gripper, widths, depths)
    # A box whose interior holds no sample point may still lie inside the solid.
    centers = (
        np.einsum("gij,gkj->gki", poses[:, :3, :3], 0.5 * (lower + upper)) + poses[:, None, :3, 3]
    )
    hit_object |= (
        _inside_by_nearest_normal(target, centers.reshape(-1, 3)).reshape(-1, 3).any(axis=1)
    )
    plane_hit = _plane_collisions(poses, lower - margin, upper + margin, plane)
    return GripperCollisions(object=hit_object, plane=plane_hit, points_between=between)


def _inside_by_nearest_normal(target: GraspTarget, queries: np.ndarray) -> np.ndarray:
    _, nearest = target.point_tree.query(queries)
    return np.sum((queries - target.points[nearest]) * target.point_normals[nearest], axis=1) < 0


def points_between_fingers(
    target: GraspTarget,
    poses: np.ndarray,
    widths: np.ndarray,
    depths: np.ndarray,
    gripper: ParallelJawGripper,
) -> np.ndarray:
    """Number of the target's dense surface points in each grasp's closing region.

    Args:
        target: the object, in the frame of the poses.
        poses: grasp poses, (G, 4, 4).
        widths: openings, (G,).
        depths: depths, (G,).
        gripper: the gripper.

    Returns:
        counts, (G,) int64. GraspNet-1Billion counts a grasp with fewer than 10 object points
        between the fingers as empty; the count depends on the sample's density
        (``GraspTarget.point_spacing``).
    """
    poses, widths, depths = _check_grasp_arrays(poses, widths, depths)
    return _point_tests(target, poses, widths, depths, gripper, 0.0)[1]


def palm_reach(
    target: GraspTarget, poses: np.ndarray, widths: np.ndarray, gripper: ParallelJawGripper
) -> np.ndarray:
    """How far the object reaches behind each grasp's closing line under the palm.

    The palm of a gripper with fixed-length fingers sits ``finger_length - depth`` behind the
    closing line (x = 0); it clears the object when that exceeds this reach.

    Args:
        target: the object, in the frame of the poses.
        poses: grasp poses, (G, 4, 4).
        widths: openings, (G,) (the palm's width follows them when ``palm_width`` is None).
        gripper: the gripper.

    Returns:
        the largest ``-x`` of the target's dense surface points within the palm's footprint
        (``|y|`` and ``|z|`` inside the palm's half width and half height), metres, (G,);
        ``-inf`` where no point lies in the footprint.
    """
    poses, widths, _ = _check_grasp_arrays(poses, widths, np.zeros(len(widths)))
    lower, upper = gripper.box_bounds(torch.as_tensor(widths), torch.zeros(len(widths)))
    palm_y = upper[:, 2, 1].to(torch.float32)
    palm_z = upper[:, 2, 2].to(torch.float32)
    reach = torch.full((poses.shape[0],), -torch.inf)
    for g, local in _local_point_chunks(target, poses):
        x, y, z = local.unbind(-1)
        under = (y.abs() < palm_y[g]) & (z.abs() < palm_z[g])
        reach[g] = torch.where(under, -x, -torch.inf).amax(0)
    return reach.numpy().astype(np.float64)


def collides_plane(
    poses: np.ndarray,
    widths: np.ndarray,
    depths: np.ndarray,
    gripper: ParallelJawGripper,
    plane: SupportPlane,
) -> np.ndarray:
    """Whether a gripper box reaches below the support plane, by its corners (exact), (G,) bool.

    Args:
        poses: grasp poses, (G, 4, 4), in the plane's frame.
        widths: openings, (G,).
        depths: depths, (G,).
        gripper: the gripper.
        plane: the support plane.
    """
    poses, widths, depths = _check_grasp_arrays(poses, widths, depths)
    if not isinstance(plane, SupportPlane):
        raise ValueError(f"plane: expected a SupportPlane, got {type(plane).__name__}")
    lower, upper = _bounds(gripper, widths, depths)
    return _plane_collisions(poses, lower, upper, plane)


def collides_exact(
    target: GraspTarget,
    poses: np.ndarray,
    widths: np.ndarray,
    depths: np.ndarray,
    gripper: ParallelJawGripper,
    plane: SupportPlane | None = None,
) -> GripperCollisions:
    """Collision check of G grasps with python-fcl (see the module docstring).

    Args:
        target: the object, in the frame of the poses.
        poses: grasp poses, (G, 4, 4).
        widths: openings, (G,).
        depths: depths, (G,).
        gripper: the gripper.
        plane: support plane in the frame of the poses, or None.

    Returns:
        the collision flags.
    """
    from trimesh.collision import CollisionManager

    poses, widths, depths = _check_grasp_arrays(poses, widths, depths)
    lower, upper = _bounds(gripper, widths, depths)
    lower, upper = lower + CONTACT_TOLERANCE, upper - CONTACT_TOLERANCE
    manager = target.collision_manager()
    plane_manager = None
    if plane is not None:
        plane_manager = CollisionManager()
        side = max(1.0, 4.0 * target.extent)
        thickness = 0.1
        normal = np.asarray(plane.normal)
        anchor = target.points.mean(axis=0)
        anchor = anchor - (plane.signed_distance(anchor) + 0.5 * thickness) * normal
        frame = np.eye(4)
        frame[:3, :3] = _frame_with_z(normal)
        frame[:3, 3] = anchor
        plane_manager.add_object(
            "plane", trimesh.creation.box(extents=(side, side, thickness)), frame
        )
    boxes: dict[tuple[float, ...], trimesh.Trimesh] = {}
    hit_object = np.zeros(poses.shape[0], bool)
    hit_plane = np.zeros(poses.shape[0], bool)
    offsets = np.tile(np.eye(4), poses.shape[:1] + (3, 1, 1))
    offsets[:, :, :3, 3] = 0.5 * (lower + upper)
    for g in range(poses.shape[0]):
        for b in range(3):
            extents = tuple(np.round(upper[g, b] - lower[g, b], 9))
            if extents not in boxes:
                boxes[extents] = trimesh.creation.box(extents=extents)
            transform = poses[g] @ offsets[g, b]
            if not hit_object[g] and manager.in_collision_single(boxes[extents], transform):
                hit_object[g] = True
            if plane_manager is not None and not hit_plane[g]:
                hit_plane[g] = plane_manager.in_collision_single(boxes[extents], transform)
    if target.watertight:
        centers = (
            np.einsum("gij,gkj->gki", poses[:, :3, :3], offsets[:, :, :3, 3])
            + poses[:, None, :3, 3]
        )
        hit_object |= target.raycaster.contains(centers.reshape(-1, 3)).reshape(-1, 3).any(axis=1)
    return GripperCollisions(object=hit_object, plane=hit_plane)


def _frame_with_z(z: np.ndarray) -> np.ndarray:
    helper = np.zeros(3)
    helper[int(np.argmin(np.abs(z)))] = 1.0
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)
