# @package _global_
# Category-level NOCS maps on the synthetic tabletop dataset: python train.py experiment=nocs
# Sized to finish within 30 minutes on 2 CPU cores, data generation included: 750 steps of 64
# crops (48k samples, about 1.9 s per step with one torch thread plus one loader process) of the
# 1,000-scene dataset generated into data/nocs on first use. Longer: trainer.max_steps=3000.
# Full scale on GPUs: experiment=nocs_gpu.
defaults:
  - override /data: nocs
  - override /model: nocs

name: nocs

trainer:
  max_steps: 750
  val_check_interval: 250
  check_val_every_n_epoch: null
  log_every_n_steps: 50

callbacks:
  model_checkpoint:
    monitor: val/acc_10deg10cm
    mode: max
