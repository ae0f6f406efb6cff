# @package _global_
# Category-level NOCS maps on the synthetic tabletop dataset: python train.py experiment=nocs
# Sized for 2 CPU cores: 2,000 steps of 64 crops (128k samples) of the 1,000-scene dataset
# generated into data/nocs on first use, one torch thread plus one loader process. Full scale on
# GPUs: experiment=nocs_gpu.
defaults:
  - override /data: nocs
  - override /model: nocs

name: nocs

trainer:
  max_steps: 2000
  val_check_interval: 500
  check_val_every_n_epoch: null
  log_every_n_steps: 50

callbacks:
  model_checkpoint:
    monitor: val/acc_10deg10cm
    mode: max
