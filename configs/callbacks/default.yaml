# checkpoints/last.ckpt in the run directory (resume with ckpt_path=...), refreshed every
# last_every_n_train_steps steps, at the end and on an interruption; the best checkpoint by
# `monitor` when an experiment names one; the learning rate in the logs; a progress bar.
model_checkpoint:
  _target_: posenet.models.checkpointing.LastStepCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: step_{step:07d}
  auto_insert_metric_name: false
  monitor: null
  mode: min
  save_top_k: 1
  save_last: true
  last_every_n_train_steps: 200
  save_on_exception: true
  every_n_train_steps: null
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: step
progress_bar:
  _target_: lightning.pytorch.callbacks.RichProgressBar
  refresh_rate: 20
