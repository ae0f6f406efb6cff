# Category-level tabletop scenes of the six NOCS categories (bottle, bowl, camera, can, laptop,
# mug), rendered with the NOCS CAMERA intrinsics. Train scenes show the 'train' procedural
# instances, val/test scenes only the held-out 'test' instances. Every key is listed with its
# default; see posenet/data/dataset_config.py and the modules it names.
name: nocs
image_size: [480, 640]  # H, W
camera: {fx: 577.5, fy: 577.5, cx: 319.5, cy: 239.5}
models:
  source: procedural
  categories: [bottle, bowl, camera, can, laptop, mug]
  indices: null          # explicit instance indices instead of the counts below
  train_instances: null  # first N 'train' instances per category (null: all 48)
  test_instances: null   # first N held-out instances per category (null: all 12)
  held_out_instances: true
scene:
  layout: tabletop
  num_objects: [3, 6]
  num_distractors: [0, 2]
  camera_distance: [0.55, 1.1]     # metres, camera to look-at point
  camera_elevation_deg: [25.0, 75.0]
  camera_roll_deg: 5.0
  placement_radius: 0.25           # metres around the look-at point
  table_half_size: [1.0, 2.0]
  object_depth: [0.5, 1.2]         # random layout only
  image_margin: 0.05
  object_gap: 0.005
  min_visible_fraction: 0.1
  min_visible_pixels: 30
  max_attempts: 10
  distractor_size: [0.03, 0.12]
randomization:
  light_count: [1, 3]
  light_kinds: [directional, point, spot]
  light_intensity: [1.5, 4.0]      # total illuminance at the scene (pyrender lux)
  light_elevation_deg: [25.0, 90.0]
  light_distance: [0.8, 2.5]
  light_color_jitter: 0.25
  spot_outer_cone_deg: [20.0, 45.0]
  ambient: [0.05, 0.35]
  metallic: [0.0, 0.6]
  roughness: [0.15, 1.0]
  texture_probability: 0.5
  texture_kinds: [stripes, checker, noise]
  texture_period: [0.02, 0.12]     # metres per texture tile on objects
  table_texture_period: [0.15, 0.8]
  background_kinds: [gradient, noise, shapes]
  background_dir: null             # a folder of images to use as backgrounds instead
depth_sensor:
  enabled: false
  sigma_constant: 0.0012
  sigma_quadratic: 0.0019
  reference_depth: 0.4
  edge_threshold: 0.02
  edge_width: 2
  edge_dropout: 0.5
splits: {train: 0.8, val: 0.1, test: 0.1}
labels: {handle_min_pixels: 20, handle_min_fraction: 0.005}
# edges: a blur along the label pass's edges; msaa: pyrender's 4x multisampling, slower
# (python -m benchmarks.bench_data_generation compares them)
render: {antialiasing: edges}
storage: {png_compression: 0, depth_compression: false}  # 1: 4x smaller rgb.png, slower
