# @package _global_
# Category-level NOCS maps on the synthetic tabletop dataset: python train.py experiment=nocs
# Sized for 2 CPU cores (at most 30 minutes including generating data/nocs on first use). For a
# GPU: trainer=gpu data.crop.crop_size=128 data.batch_size=128 model.encoder=resnet34
# trainer.max_steps=40000 data.sources.synthetic.generate.num_scenes=20000 (see README).
defaults:
  - override /data: nocs
  - override /model: nocs

name: nocs

trainer:
  max_steps: 3000
  val_check_interval: 1000
  check_val_every_n_epoch: null
  log_every_n_steps: 50

callbacks:
  model_checkpoint:
    monitor: val/acc_10deg10cm
    mode: max
