# Every path the training run reads or writes. Commands run from the repository root; set
# paths.root_dir to run from elsewhere.
root_dir: ${hydra:runtime.cwd}
# Generated datasets (git-ignored): configs/data/* point into it.
data_dir: ${paths.root_dir}/data
# This run's directory (config.yaml, logs, checkpoints/, test_errors.npz), chosen by Hydra.
output_dir: ${hydra:runtime.output_dir}
