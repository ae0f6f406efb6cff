import math

import numpy as np
import pytest
import torch
import trimesh

from posenet.grasp.contacts import finger_contacts
from posenet.grasp.grasps import grasp_frames
from posenet.grasp.quality import min_friction
from posenet.grasp.target import GraspTarget


def test_fingers_touch_the_opposite_faces_of_a_box(box_target):
    # Closing along x across the 4 cm side, approach along -z.
    poses = grasp_frames(np.zeros((1, 3)), [[0.0, 0.0, -1.0]], [[1.0, 0.0, 0.0]])
    contacts = finger_contacts(box_target, poses, np.array([0.06]))
    assert contacts.found.tolist() == [True]
    np.testing.assert_allclose(contacts.points[0], [[-0.02, 0, 0], [0.02, 0, 0]], atol=1e-6)
    np.testing.assert_allclose(contacts.normals[0], [[-1, 0, 0], [1, 0, 0]], atol=1e-9)


def test_contacts_move_rigidly_with_object_and_grasp(box_mesh, random_pose):
    rng = np.random.default_rng(0)
    centers = rng.uniform(-0.01, 0.01, (20, 3))
    closing = np.tile([0.0, 1.0, 0.0], (20, 1)) + rng.normal(scale=0.2, size=(20, 3))
    poses = grasp_frames(centers, rng.normal(size=(20, 3)), closing)
    widths = np.full(20, 0.08)
    reference = finger_contacts(GraspTarget(box_mesh), poses, widths)
    T = random_pose(1)
    moved = finger_contacts(GraspTarget(box_mesh.copy().apply_transform(T)), T @ poses, widths)
    np.testing.assert_array_equal(moved.found, reference.found)
    assert reference.found.all()
    np.testing.assert_allclose(moved.points, reference.points @ T[:3, :3].T + T[:3, 3], atol=1e-6)
    np.testing.assert_allclose(moved.normals, reference.normals @ T[:3, :3].T, atol=1e-9)
    # Contacts lie on the surface and on the closing line.
    on_surface = trimesh.proximity.closest_point(box_mesh, reference.points.reshape(-1, 3))[1]
    assert on_surface.max() < 1e-6
    offsets = reference.points - centers[:, None, :]
    unit = poses[:, None, :3, 1]
    np.testing.assert_allclose(np.linalg.norm(np.cross(offsets, unit), axis=-1), 0.0, atol=1e-6)


def test_no_contact_when_the_line_misses_or_a_finger_starts_inside(box_target):
    poses = grasp_frames(
        np.array([[0.0, 0.0, 0.0], [0.2, 0.0, 0.0]]), [[0.0, 0.0, -1.0]] * 2, [[1.0, 0.0, 0.0]] * 2
    )
    # First grasp: 2 cm opening on a 4 cm side, so both fingers start inside the box.
    contacts = finger_contacts(box_target, poses, np.array([0.02, 0.06]))
    assert contacts.found.tolist() == [False, False]
    assert np.isnan(contacts.points).all() and np.isnan(contacts.normals).all()


@pytest.mark.parametrize("mu", [0.2, 0.4, 0.8])
def test_off_centre_cylinder_grasp_flips_at_the_analytic_offset(mu):
    # A cylinder of radius R (axis z) squeezed along y at offset d along x: the contact normals
    # are tilted by asin(d / R), so the grasp holds up to d = R mu / sqrt(1 + mu^2). The mesh's
    # facets (0.25 deg) are far finer than the 5% offset margin (over 0.5 deg).
    radius = 0.03
    target = GraspTarget(trimesh.creation.cylinder(radius=radius, height=0.04, sections=720))
    flip = radius * mu / math.sqrt(1 + mu**2)
    offsets = np.array([0.95 * flip, 1.05 * flip])
    centers = np.stack([offsets, np.zeros(2), np.zeros(2)], axis=1)
    poses = grasp_frames(centers, [[0.0, 0.0, -1.0]] * 2, [[0.0, 1.0, 0.0]] * 2)
    contacts = finger_contacts(target, poses, np.full(2, 0.08))
    assert contacts.found.all()
    p, n = torch.as_tensor(contacts.points), torch.as_tensor(contacts.normals)
    mu_min = min_friction(p[:, 0], n[:, 0], p[:, 1], n[:, 1]).numpy()
    analytic = offsets / np.sqrt(radius**2 - offsets**2)
    np.testing.assert_allclose(mu_min, analytic, rtol=0.02)
    assert (mu_min <= mu).tolist() == [True, False]


def test_thin_wall_gives_contacts_on_both_sides_of_the_wall():
    # A tube: closing across one wall from inside the cavity to outside.
    tube = GraspTarget(trimesh.creation.annulus(r_min=0.03, r_max=0.034, height=0.05))
    poses = grasp_frames(np.array([[0.032, 0.0, 0.0]]), [[0.0, 0.0, -1.0]], [[1.0, 0.0, 0.0]])
    contacts = finger_contacts(tube, poses, np.array([0.014]))
    assert contacts.found.all()
    np.testing.assert_allclose(
        np.linalg.norm(contacts.points[0, :, :2], axis=1), [0.03, 0.034], atol=2e-4
    )
