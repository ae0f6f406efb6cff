"""posenet.grasp: parallel-jaw grasps on object meshes, and whether they survive pose errors.

- :mod:`~posenet.grasp.gripper`: the gripper and the grasp frame (approach x, closing y).
- :mod:`~posenet.grasp.grasps`: a batch of grasps with labels, and its .npz format.
- :mod:`~posenet.grasp.quality`: two-contact minimum friction, general force closure.
- :mod:`~posenet.grasp.raycast`, :mod:`~posenet.grasp.target`, :mod:`~posenet.grasp.contacts`:
  ray casting, the prepared object, finger contacts.
- :mod:`~posenet.grasp.collision`: exact (python-fcl) and fast (torch) gripper collisions.
- :mod:`~posenet.grasp.labelling`, :mod:`~posenet.grasp.synthesis`: labels and antipodal
  sampling.
- :mod:`~posenet.grasp.transfer`, :mod:`~posenet.grasp.evaluation`: grasps through poses,
  success under estimated poses, GraspNet's ranking metrics.
- :mod:`~posenet.grasp.drawing`: grasps drawn on images.
- ``python -m posenet.grasp.annotate``: annotate mesh folders, BOP models or procedural shapes.
"""

from posenet.grasp.collision import SupportPlane, collides_exact, collides_fast
from posenet.grasp.grasps import Grasps
from posenet.grasp.gripper import GRIPPER_PRESETS, ParallelJawGripper
from posenet.grasp.quality import FRICTION_GRID, force_closure, min_friction
from posenet.grasp.synthesis import synthesize_grasps
from posenet.grasp.target import GraspTarget

__all__ = [
    "FRICTION_GRID",
    "GRIPPER_PRESETS",
    "GraspTarget",
    "Grasps",
    "ParallelJawGripper",
    "SupportPlane",
    "collides_exact",
    "collides_fast",
    "force_closure",
    "min_friction",
    "synthesize_grasps",
]
