# PointNocs: the object's depth points inside its mask (data.crop.labels: true) -> a PointNet
# segmentation network -> per-point NOCS coordinates in 32 bins per axis (as NOCS), per category;
# the loss of bottles, bowls and cans is the minimum over their symmetry rotations; similarity
# pose by RANSAC-Umeyama on the depth, as the image model (model: nocs).
_target_: posenet.models.point_correspondence.PointNocs
num_classes: ${data.num_classes}
coordinates: bins
bins: 32
# per-point layers, layers before the max pool, per-point head
local_widths: [64, 128]
global_widths: [256]
head_widths: [128, 64]
# points sampled per crop in training (and for the global feature in evaluation)
num_points: 256
min_points: 16
radius_percentile: 90.0
eval_seed: 0
ransac_threshold: 0.1
ransac_iterations: 128
optimization:
  optimizer: adam
  lr: 1.0e-3
  weight_decay: 0.0
  scheduler: cosine
  warmup_steps: 0
