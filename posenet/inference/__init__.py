"""posenet.inference: from network outputs to poses, refinement and grasps in the camera frame.

- :mod:`~posenet.inference.estimate`: :class:`PoseEstimate`, the result per object, with timings.
- :mod:`~posenet.inference.crop_correspondences`: crop pixels back to the full image.
- :mod:`~posenet.inference.dense_fitting`: RANSAC-Umeyama fits of NOCS (similarity and box size)
  and instance coordinates (rigid) to depth.
- :mod:`~posenet.inference.pnp`: PnP-RANSAC on 2D-3D correspondences (RGB only).
- :mod:`~posenet.inference.refinement`: ICP refinement against the observed depth.
- :mod:`~posenet.inference.estimator`: :class:`PoseEstimator`, a trained model to estimates.
"""

from posenet.inference.dense_fitting import DenseFit, fit_nocs_similarity, fit_rigid, nocs_box_size
from posenet.inference.estimate import PoseEstimate, StageTimings
from posenet.inference.estimator import PoseEstimator, model_kind
from posenet.inference.pnp import PnpFit, fit_pnp
from posenet.inference.refinement import IcpRefinement, model_surface_samples, refine_with_icp

__all__ = [
    "DenseFit",
    "IcpRefinement",
    "PnpFit",
    "PoseEstimate",
    "PoseEstimator",
    "StageTimings",
    "fit_nocs_similarity",
    "fit_pnp",
    "fit_rigid",
    "model_kind",
    "model_surface_samples",
    "nocs_box_size",
    "refine_with_icp",
]
