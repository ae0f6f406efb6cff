# Instance-level scenes: a fixed set of twelve procedural objects (instances 0 and 1 of every
# category) treated as known CAD models, rotated uniformly on SO(3) in front of the camera.
# The default instance-level benchmark, since no mesh folder ships with posenet. Keys not
# listed take posenet's defaults, which configs/dataset/nocs.yaml spells out.
name: instance
image_size: [480, 640]
camera: {fx: 577.5, fy: 577.5, cx: 319.5, cy: 239.5}
models:
  source: procedural
  categories: [bottle, bowl, camera, can, laptop, mug]
  indices: [0, 1]
  held_out_instances: false
scene:
  layout: random
  num_objects: [3, 6]
  num_distractors: [0, 2]
  object_depth: [0.5, 1.1]
  min_visible_fraction: 0.1
  min_visible_pixels: 30
randomization:
  light_count: [1, 3]
  texture_probability: 0.5
splits: {train: 0.8, val: 0.1, test: 0.1}
