# checkpoints/last.ckpt in the run directory (resume with ckpt_path=...), the learning rate in
# the logs and a progress bar.
model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: step_{step:07d}
  auto_insert_metric_name: false
  monitor: null
  mode: min
  save_top_k: 1
  save_last: true
  every_n_train_steps: null
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: step
progress_bar:
  _target_: lightning.pytorch.callbacks.RichProgressBar
  refresh_rate: 20
