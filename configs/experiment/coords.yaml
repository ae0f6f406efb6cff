# @package _global_
# Instance-level dense object coordinates on the synthetic instance dataset:
#   python train.py experiment=coords
defaults:
  - override /data: instance
  - override /model: coords

name: coords

trainer:
  max_steps: 2000
  val_check_interval: 500
  check_val_every_n_epoch: null
  log_every_n_steps: 50

callbacks:
  model_checkpoint:
    monitor: val/acc_10deg10cm
    mode: max
