# @package _global_
# The rotation-representation sanity test of Zhou et al. (CVPR 2019), "On the Continuity of
# Rotation Representations in Neural Networks":
#   python train.py -m experiment=rotation_sanity \
#     model.rotation=euler,axis_angle,quaternion,rot6d,rot9d seed=0,1,2
#   python -m posenet.reports.ablation multirun/rotation_sanity/<date_time>
# 5,000 steps of 256 rotations, tested on 50,000 fixed uniform rotations; model.loss=geodesic
# switches the loss for the whole sweep.
defaults:
  - override /data: rotations
  - override /model: rotation_autoencoder

name: rotation_sanity

trainer:
  max_steps: 5000
  val_check_interval: 1000
  check_val_every_n_epoch: null
  log_every_n_steps: 100
  enable_model_summary: false

callbacks:
  test_errors:
    _target_: posenet.models.error_recorder.TestErrorRecorder
    path: ${paths.output_dir}/test_errors.npz
