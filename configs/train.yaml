# Training entry point: python train.py experiment=<name> (configs/experiment/)
# Groups as in lightning-hydra-template; an experiment overrides the groups it needs. Without an
# experiment the defaults below train the category-level NOCS model.
defaults:
  - _self_
  - data: nocs
  - model: nocs
  - trainer: cpu
  - logger: csv
  - callbacks: default
  - paths: default
  - hydra: default
  - experiment: null
  - debug: null
  # The data part of a debug mode, per data config (data_debug/<data>_<debug>.yaml), since a
  # tiny dataset is spelled differently for crops of rendered scenes and for rotations.
  - optional data_debug: ${data}_${debug}

# Name of the task: it names the run directory and the ablation report refuses to mix names.
name: nocs
seed: 0
# Intra-op threads of torch. One thread for the model and data.num_workers loader processes
# suit a 2-core machine: more busy threads than cores make torch's threads wait on each other,
# and a step slows by orders of magnitude on a loaded machine. On a larger CPU raise it, or set
# null for torch's default (one per core).
torch_threads: 1
# A checkpoint to resume from (a run's checkpoints/last.ckpt): the step count continues.
ckpt_path: null
# Fit, then evaluate the final weights on the test split.
train: true
test: true
