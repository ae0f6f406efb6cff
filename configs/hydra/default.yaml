# One directory per run under outputs/, one per sweep under multirun/ with a subdirectory per job,
# relative to the directory train.py is started from (the repository root). The sweep directory
# is resolved before any job runs, so it cannot depend on paths.* (which reads hydra:runtime).
# Names are the start time to the microsecond and the process id (posenet.run_files: the
# entry points register ${pid:}): they sort by time and two runs started together never share
# a directory; train.py and eval.py also refuse a directory that holds another run's files.
run:
  dir: outputs/${name}/${now:%Y-%m-%d_%H-%M-%S.%f}-${pid:}
sweep:
  dir: multirun/${name}/${now:%Y-%m-%d_%H-%M-%S.%f}-${pid:}
  subdir: ${hydra.job.num}
job:
  chdir: false
