# Evaluation entry point:
#   python eval.py ckpt_path=outputs/<name>/<run>/checkpoints/last.ckpt [refine=icp|none] [grasp=true]
#   python eval.py ckpt_path=... detections=<BOP detections .json>   (crops from a detector)
#   python eval.py predictions=<results.csv|results.json> data.root=<dataset>
#   python eval.py predictions=<results_*.pkl file or a folder of them>   (no data.root)
# A checkpoint is evaluated with its run's own config.yaml (found next to the checkpoint or one
# directory up; run_config=<path> names it) on the test split of the run's dataset; keys below
# override it. Results go to this evaluation's own directory (outputs/eval/<date_time>-<pid>).
defaults:
  - _self_
  - paths: default
  - hydra: default

name: eval
# A trained checkpoint (a run's checkpoints/last.ckpt), or null to score `predictions`.
ckpt_path: null
# The run's saved configuration; null: config.yaml next to the checkpoint or in its parent.
run_config: null
# A results file to score without a model: a BOP CSV (instance level, scene_id,im_id,obj_id,
# score,R,t,time, t in mm) or the NOCS results JSON of posenet.metrics.nocs_map (category level),
# or the published per-image NOCS results pickles (NOCS, SPD, SGPA, DualPoseNet, GPV-Pose,
# HS-Pose: a .pkl file or a folder of them), which carry their own ground truths, so data.*
# is not read (posenet.metrics.nocs_pickles; loaded with a restricted unpickler).
predictions: null
# Checkpoint mode: crop around the detections of a BOP detections JSON (BOP's default
# detections: scene_id, image_id, category_id, bbox [x, y, w, h] px, score, time, optional
# segmentation as COCO RLE) instead of the ground-truth boxes (posenet.evaluation.detections).
# category_id: the obj_id (instance level) or the NOCS class id (category level); a native
# posenet scene is (scene_id, image_id 0). Point models need the segmentations. null: ground truth.
detections: null
data:
  # Dataset root (native posenet or BOP layout); null: the run's dataset (checkpoint mode).
  root: null
  split: test
  # Objects less visible than this are not evaluated (BOP's 0.1); visible ones that get no
  # estimate count as misses.
  min_visible_fraction: 0.1
  # Smallest visible box (or detection box) that gets a crop, pixels; null: the run's
  # data.crop.min_box_size. A smaller detection gives a failed estimate.
  min_box_size: null
  # Evaluate only the first N images of the split (null: all).
  limit: null
# cpu, cuda, or auto (cuda when available).
device: auto
seed: 0
torch_threads: null
progress: true
# DenseCoords: umeyama (3D-3D with depth) or pnp (RGB only, PnP-RANSAC). NOCS always fits a
# similarity to depth; a direct model needs no fit.
fitting: umeyama
# icp or none; null: icp for DenseCoords (with the depth and the known models), none otherwise.
refine: null
estimator:
  box_size: percentile      # NOCS box size: percentile or legacy (2 * max |nocs - 0.5|)
  box_percentile: 98.0
  mask_threshold: null      # null: the model's own
  ransac_threshold: 0.1
  ransac_iterations: 128
  min_inlier_ratio: 0.1
  legacy_ransac: false
  pnp_method: epnp
  pnp_reprojection_error: 2.0
  pnp_iterations: 200
  icp_method: point_to_plane
  icp_distances: [0.02, 0.01, 0.005]
  icp_iterations: 30
  icp_min_fitness: 0.3
  icp_model_points: 3000
  icp_max_observed: 2000
# BOP errors at instance level (posenet.evaluation.scoring).
bop:
  # MSSD/MSPD maxima over the mesh `vertices` (as the BOP toolkit) or the 1,000 `sampled`
  # surface points of ADD(-S) (lower errors than BOP's).
  points: vertices
  # Continuous symmetries in ceil(pi / max_sym_disc_step) rotations (bop_toolkit: 0.01, 315).
  max_sym_disc_step: 0.01
  # VSD from depth renderings of each target in the estimated and true pose against the image's
  # depth (pyrender, EGL); adds AR_VSD and BOP's AR = mean(AR_VSD, AR_MSSD, AR_MSPD).
  vsd: false
# Qualitative images with boxes (and grasps) drawn.
num_qualitative: 4
# Grasp success under the estimated poses (posenet.evaluation.grasp_scoring).
grasp: false
grasping:
  top_k: 10
  # CAD-frame grasps: the annotations in `library` (python -m posenet.grasp.annotate), else
  # `count` candidates synthesized with `seed` and cached in `library`/cache.
  library: null             # null: <data.root>/models/grasps
  count: 500
  seed: 0
  mode: 6dof
  gripper: franka
  collision: exact          # collision checks on the true pose: exact (python-fcl) or fast
  # Category level: grasps of the instance's own model (instance) or of the category's first
  # training model (canonical), moved through the NOCS similarity pose.
  category_shape: instance
  draw_mu: 0.8
  draw_per_object: 3
