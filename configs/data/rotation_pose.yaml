# Direct pose regression under uniformly random full rotations (rotation_pose): the instance
# dataset restricted to the asymmetric categories (camera, laptop, mug; two instances each), so
# that the rotation error of every view is well defined. Generated into data/rotation_pose.
defaults:
  - instance
  - _self_

sources:
  synthetic:
    root: ${paths.data_dir}/rotation_pose
    generate:
      num_scenes: 1500
      dataset:
        name: rotation_pose
        models:
          categories: [camera, laptop, mug]
num_classes: 6
crop:
  labels: false
