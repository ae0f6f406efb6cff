# @package _global_
# Rotation-representation ablation on partial point clouds (Zhou et al. 2019, section 5; Levinson
# et al. 2020): PointPose on the depth points of cameras, laptops and mugs under uniformly random
# full rotations (the rotation_pose data), the same network, loss and schedule for every
# representation:
#   python train.py -m experiment=rotation_points \
#     model.rotation=euler,axis_angle,quaternion,rot6d,rot9d seed=0,1,2
#   python -m posenet.reports.ablation multirun/rotation_points/<date_time>
# Sized for about 5 minutes per run on 2 quiet CPU cores (one torch thread, one loader process).
# At this size rot6d (seed 0) does not learn the rotation yet: a 105 deg test median (README);
# the <= 10 deg target needs far more steps than 5 CPU minutes give.
defaults:
  - override /data: rotation_pose
  - override /model: points

name: rotation_points

# The points and the mask come with the labels; 64 px crops with label_stride 2 give 32x32 label
# pixels, of which the object covers about 270 (median; 135 for the smallest 5%).
data:
  crop:
    crop_size: 64
    label_stride: 2
    labels: true
  batch_size: 32

# A PointNet of 32-64-128 channels on 256 points: about 70 ms per step of 32 crops on one
# thread; 2,400 steps and the three splits' caching (about 90 s) fit in 5 minutes.
model:
  loss: chordal
  widths: [32, 64, 128]
  num_points: 256

trainer:
  max_steps: 2400
  val_check_interval: 800
  check_val_every_n_epoch: null
  log_every_n_steps: 50

callbacks:
  test_errors:
    _target_: posenet.models.error_recorder.TestErrorRecorder
    path: ${paths.output_dir}/test_errors.npz
