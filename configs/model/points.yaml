# PointPose: the object's depth points inside its mask (data.crop.labels: true) -> a PointNet ->
# rotation (model.rotation: euler, axis_angle, quaternion, rot6d, rot9d) and a translation offset
# from the points' centroid in units of their radius.
_target_: posenet.models.point_pose.PointPose
rotation: rot6d
# chordal, geodesic or point_matching (symmetry aware), identical for every representation.
loss: chordal
# the shared per-point MLP (PointNet: 64, 128, 1024)
widths: [64, 128, 1024]
head_hidden: [256]
num_classes: ${data.num_classes}
num_points: 1024
# crops with fewer valid points get no estimate (counted as misses)
min_points: 16
radius_percentile: 90.0
eval_seed: 0
rotation_weight: 1.0
translation_weight: 1.0
optimization:
  optimizer: adam
  lr: 1.0e-3
  weight_decay: 0.0
  scheduler: cosine
  warmup_steps: 0
