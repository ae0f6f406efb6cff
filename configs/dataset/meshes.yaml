# Instance-level scenes of your own meshes: every .obj/.ply/.stl/.glb/.gltf/.off file of
# mesh_dir (given on the command line: mesh_dir=<folder>), rotated uniformly on SO(3).
name: meshes
image_size: [480, 640]
camera: {fx: 577.5, fy: 577.5, cx: 319.5, cy: 239.5}
models:
  source: mesh_folder
  mesh_dir: ${oc.select:mesh_dir,null}
  unit: 1.0  # metres per file unit, or m / cm / mm
scene:
  layout: random
  num_objects: [3, 6]
  num_distractors: [0, 2]
  object_depth: [0.5, 1.1]
randomization:
  light_count: [1, 3]
splits: {train: 0.8, val: 0.1, test: 0.1}
