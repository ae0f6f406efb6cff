# @package _global_
# Instance-level direct pose regression (rotation + scale-invariant translation) on the synthetic
# instance dataset: python train.py experiment=direct model.rotation=rot6d
defaults:
  - override /data: instance
  - override /model: direct

name: direct

data:
  crop:
    labels: false

trainer:
  max_steps: 2000
  val_check_interval: 500
  check_val_every_n_epoch: null
  log_every_n_steps: 50

callbacks:
  model_checkpoint:
    monitor: val/acc_10deg10cm
    mode: max
