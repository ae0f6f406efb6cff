# Dataset generation: python -m posenet.data.generate dataset=<nocs|instance|meshes> \
#     num_scenes=<N> output_dir=<dir> seed=<s> workers=<w> [mesh_dir=<folder>]
# The dataset group (configs/dataset/*.yaml) describes the data; this file how many scenes,
# where, and with how many rendering processes. A restart with the same dataset config and seed
# resumes an interrupted run.
defaults:
  - dataset: nocs
  - override hydra/job_logging: stdout
  - _self_

num_scenes: 100
# Relative paths are resolved against the directory the command runs from.
output_dir: data/${dataset.name}
seed: 0
# Rendering processes; 1 renders in the main process. Each worker holds one OffscreenRenderer.
workers: 1
# Render one shard only: "i/n" (0 <= i < n) is the i-th of n contiguous ranges of scene indices,
# for generation across machines; python -m posenet.data.shards merges the shards' folders.
shard: null
# Show a progress bar with samples per second.
progress: true
# Folder of meshes for dataset=meshes (metres unless dataset.models.unit says otherwise).
mesh_dir: null

# Hydra writes nothing of its own: no outputs/ directory, no .hydra/ copy, no log file.
hydra:
  output_subdir: null
  run:
    dir: .
  job:
    chdir: false
