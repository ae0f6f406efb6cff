# Training entry point: python train.py experiment=<nocs|coords|direct|rotation_sanity|rotation_pose>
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

# Name of the task: it names the run directory and the ablation report refuses to mix names.
name: nocs
seed: 0
# Intra-op threads of torch (null: torch's default, one per core). Small models train faster
# on one thread, and a run sharing its cores with others loses less to thread contention.
torch_threads: null
# A checkpoint to resume from (a run's checkpoints/last.ckpt): the step count continues.
ckpt_path: null
# Fit, then evaluate the final weights on the test split.
train: true
test: true
