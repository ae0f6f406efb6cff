# @package _global_
# Rotation-representation ablation on images: DirectPose on crops of objects under uniformly
# random full rotations, the same network, loss and schedule for every representation:
#   python train.py -m experiment=rotation_pose \
#     model.rotation=euler,axis_angle,quaternion,rot6d,rot9d seed=0,1,2
#   python -m posenet.reports.ablation multirun/rotation_pose/<date_time>
# Sized for at most 10 minutes per run on 2 CPU cores. For a GPU: trainer=gpu
# trainer.max_steps=30000 data.batch_size=128 data.crop.crop_size=128
# data.sources.synthetic.generate.num_scenes=20000 (see README).
defaults:
  - override /data: rotation_pose
  - override /model: direct

name: rotation_pose

# The small encoder (a strided conv pyramid, global pooling) trains about twice as fast as a
# ResNet-18 on 64 px crops; every representation gets the same one.
model:
  loss: chordal
  encoder: small
  base_channels: 16

trainer:
  max_steps: 1500
  val_check_interval: 500
  check_val_every_n_epoch: null
  log_every_n_steps: 50

callbacks:
  test_errors:
    _target_: posenet.models.error_recorder.TestErrorRecorder
    path: ${paths.output_dir}/test_errors.npz
