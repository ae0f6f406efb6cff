# @package _global_
# The rotation_pose ablation at full scale on one GPU: 20,000 scenes, 128 px crops, a ResNet-34,
# 30,000 steps of 128 crops per run, 8 loader workers:
#   python train.py -m experiment=rotation_pose_gpu \
#     model.rotation=euler,axis_angle,quaternion,rot6d,rot9d seed=0,1,2
defaults:
  - rotation_pose
  - override /trainer: gpu

name: rotation_pose_gpu
torch_threads: null

data:
  sources:
    synthetic:
      root: ${paths.data_dir}/rotation_pose_20k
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

trainer:
  max_steps: 30000
  val_check_interval: 5000
