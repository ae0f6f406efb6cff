# @package _global_
# Full-scale NOCS training on one GPU (several with trainer=ddp): 20,000 generated scenes, 128 px
# crops predicting 64 px maps, a ResNet-34 U-Net, 60,000 steps of 128 crops, 8 loader workers:
#   python train.py experiment=nocs_gpu
# The dataset lands in data/nocs_20k (generated on first use with 8 rendering processes).
defaults:
  - nocs
  - override /trainer: gpu

name: nocs_gpu
torch_threads: null

data:
  sources:
    synthetic:
      root: ${paths.data_dir}/nocs_20k
      generate:
        num_scenes: 20000
        workers: 8
  crop:
    crop_size: 128
    # 20,000 scenes of regions would not fit in memory: the 8 workers read scenes per crop.
    cache: false
  batch_size: 128
  eval_batch_size: 256
  num_workers: 8

model:
  encoder: resnet34
  decoder_width: 128

trainer:
  max_steps: 60000
  val_check_interval: 5000
