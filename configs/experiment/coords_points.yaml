# @package _global_
# Instance-level object coordinates from the object's depth points:
#   python train.py experiment=coords_points
# The same data as experiment=coords (data/instance) and the same evaluation (depth fit, ICP
# with eval.py estimator.refine=icp); the network sees the crop's back-projected depth inside
# the object's mask, not its RGB.
defaults:
  - override /data: instance
  - override /model: points_coords

name: coords_points

data:
  batch_size: 32

trainer:
  max_steps: 3000
  val_check_interval: 750
  check_val_every_n_epoch: null
  log_every_n_steps: 50

callbacks:
  model_checkpoint:
    monitor: val/acc_10deg10cm
    mode: max
