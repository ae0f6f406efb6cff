"""Labelling grasps on an object: friction, collisions and emptiness, as GraspNet-1Billion does.

For each grasp at its final pose: the fingers' contacts are cast on the mesh
(:func:`posenet.grasp.contacts.finger_contacts`), ``mu_min`` follows from the two contacts
(:func:`posenet.grasp.quality.min_friction`; ``inf`` when a finger touches nothing), the gripper
boxes are checked against the object and the support plane, and the grasp is empty when fewer
than ``empty_threshold`` dense surface points lie between the fingers.
"""

from __future__ import annotations

import numpy as np
import torch
import trimesh

from posenet.assets.model import ObjectModel
from posenet.grasp.collision import (
    SupportPlane,
    collides_exact,
    collides_fast,
    points_between_fingers,
)
from posenet.grasp.contacts import finger_contacts
from posenet.grasp.grasps import Grasps
from posenet.grasp.gripper import ParallelJawGripper
from posenet.grasp.quality import min_friction
from posenet.grasp.target import GraspTarget, as_grasp_target

__all__ = ["COLLISION_METHODS", "EMPTY_THRESHOLD", "label_grasps"]

EMPTY_THRESHOLD = 10
"""GraspNet-1Billion: fewer than 10 object points between the fingers make a grasp empty."""

COLLISION_METHODS = ("exact", "fast")


def label_grasps(
    model: ObjectModel | trimesh.Trimesh | GraspTarget,
    grasps: Grasps,
    gripper: ParallelJawGripper | str | dict | None = None,
    plane: SupportPlane | None = None,
    collision: str = "fast",
    empty_threshold: int = EMPTY_THRESHOLD,
) -> Grasps:
    """The grasps with fresh labels computed on ``model`` at their poses.

    Args:
        model: the object, in the frame of the grasps' poses.
        grasps: grasps (their labels, if any, are ignored).
        gripper: the gripper (see :meth:`ParallelJawGripper.from_config`); None uses the grasps'
            own gripper, else the default.
        plane: support plane in the frame of the poses, or None for a free-floating object.
        collision: ``"fast"`` (batched torch) or ``"exact"`` (python-fcl).
        empty_threshold: a grasp with fewer dense surface points between its fingers is empty.

    Returns:
        labelled grasps, same poses, widths and depths.
    """
    if not isinstance(grasps, Grasps):
        raise ValueError(f"grasps: expected a Grasps, got {type(grasps).__name__}")
    if collision not in COLLISION_METHODS:
        raise ValueError(
            f"collision: unknown method {collision!r}; expected one of {list(COLLISION_METHODS)}"
        )
    if (
        isinstance(empty_threshold, bool)
        or not isinstance(empty_threshold, int)
        or empty_threshold < 0
    ):
        raise ValueError(f"empty_threshold: expected an integer >= 0, got {empty_threshold!r}")
    if plane is not None and not isinstance(plane, SupportPlane):
        raise ValueError(f"plane: expected a SupportPlane or None, got {type(plane).__name__}")
    gripper = ParallelJawGripper.from_config(gripper if gripper is not None else grasps.gripper)
    target = as_grasp_target(model)
    count = len(grasps)
    contacts = finger_contacts(target, grasps.poses, grasps.widths)
    mu_min = np.full(count, np.inf)
    if contacts.found.any():
        found = contacts.found
        points = torch.as_tensor(contacts.points[found])
        normals = torch.as_tensor(contacts.normals[found])
        mu_min[found] = min_friction(
            points[:, 0], normals[:, 0], points[:, 1], normals[:, 1]
        ).numpy()
    check = collides_fast if collision == "fast" else collides_exact
    flags = check(target, grasps.poses, grasps.widths, grasps.depths, gripper, plane=plane)
    between = flags.points_between
    if between is None:
        between = points_between_fingers(
            target, grasps.poses, grasps.widths, grasps.depths, gripper
        )
    return Grasps(
        poses=grasps.poses.copy(),
        widths=grasps.widths.copy(),
        depths=grasps.depths.copy(),
        mu_min=mu_min,
        collision_object=flags.object,
        collision_plane=flags.plane,
        empty=between < empty_threshold,
        contacts=contacts.points,
        contact_normals=contacts.normals,
        gripper=gripper,
    )
