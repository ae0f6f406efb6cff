# One directory per run under outputs/, one per sweep under multirun/ with a subdirectory per job,
# relative to the directory train.py is started from (the repository root). The sweep directory
# is resolved before any job runs, so it cannot depend on paths.* (which reads hydra:runtime).
run:
  dir: outputs/${name}/${now:%Y-%m-%d_%H-%M-%S}
sweep:
  dir: multirun/${name}/${now:%Y-%m-%d_%H-%M-%S}
  subdir: ${hydra.job.num}
job:
  chdir: false
