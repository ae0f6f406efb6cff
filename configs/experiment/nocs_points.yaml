# @package _global_
# Category-level NOCS from the object's depth points: python train.py experiment=nocs_points
# The same data as experiment=nocs (data/nocs, generated on first use) and the same evaluation;
# the network sees the crop's back-projected depth inside the object's mask, not its RGB.
# Sized for 2 CPU cores with one torch thread plus one loader process (the measured time and
# figures are in the README).
defaults:
  - override /data: nocs
  - override /model: points_nocs

name: nocs_points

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
