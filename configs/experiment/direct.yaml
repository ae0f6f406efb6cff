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

# Sized for the issue's hour on 2 CPU cores: a step of 64 crops takes about 2.5 s here
# (docs/results/benchmarks.md, training_throughput), so 1,300 steps and two validations fit with
# the crops' caching and the test step.
trainer:
  max_steps: 1300
  val_check_interval: 650
  check_val_every_n_epoch: null
  log_every_n_steps: 50

callbacks:
  model_checkpoint:
    monitor: val/acc_10deg10cm
    mode: max
