# Co-training: the synthetic instance dataset plus a second, real dataset in BOP format (or any
# posenet dataset), sampled 3:1. Point data.sources.real.root at your data, e.g.
#   python train.py experiment=coords data=cotrain data.sources.real.root=/data/lmo_bop
# The real source is read, never generated; without it the run stops with an error naming the path.
defaults:
  - instance
  - _self_

sources:
  synthetic:
    ratio: 3.0
  real:
    root: ${paths.data_dir}/real
    ratio: 1.0
    splits: {train: train, val: null, test: null}
