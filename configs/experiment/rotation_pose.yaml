# @package _global_
# Rotation-representation ablation on images: DirectPose on crops of objects under uniformly
# random full rotations, the same network, loss and schedule for every representation:
#   python train.py -m experiment=rotation_pose \
#     model.rotation=euler,axis_angle,quaternion,rot6d,rot9d seed=0,1,2
#   python -m posenet.reports.ablation multirun/rotation_pose/<date_time>
# Sized for at most 10 minutes per run on 2 CPU cores (one torch thread, one loader process):
# 1,200 steps of 64 crops at 32 px. At this size no representation gets far from chance on
# images (README); the full-scale run is experiment=rotation_pose_gpu.
defaults:
  - override /data: rotation_pose
  - override /model: direct

name: rotation_pose

# The small encoder (a strided conv pyramid, global pooling) trains about twice as fast as a
# ResNet-18 on 64 px crops; every representation gets the same one.
data:
  crop:
    crop_size: 32

model:
  loss: chordal
  encoder: small
  base_channels: 16

trainer:
  max_steps: 1200
  val_check_interval: 400
  check_val_every_n_epoch: null
  log_every_n_steps: 50

callbacks:
  test_errors:
    _target_: posenet.models.error_recorder.TestErrorRecorder
    path: ${paths.output_dir}/test_errors.npz
