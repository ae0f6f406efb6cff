# One directory per run under outputs/, one per sweep under multirun/ with a subdirectory per job.
run:
  dir: ${paths.root_dir}/outputs/${name}/${now:%Y-%m-%d_%H-%M-%S}
sweep:
  dir: ${paths.root_dir}/multirun/${name}/${now:%Y-%m-%d_%H-%M-%S}
  subdir: ${hydra.job.num}
job:
  chdir: false
