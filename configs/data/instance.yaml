# Instance-level crops of the synthetic instance dataset (configs/dataset/instance.yaml: twelve
# known procedural objects, uniformly random rotations), generated into data/instance on first use.
defaults:
  - nocs
  - override /dataset@sources.synthetic.generate.dataset: instance
  - _self_

sources:
  synthetic:
    root: ${paths.data_dir}/instance
classes: object
num_classes: 12
