# Weights & Biases, offline unless configured: logger.wandb.offline=false (after wandb login)
# syncs to the server; offline runs can be uploaded later with `wandb sync`.
wandb:
  _target_: lightning.pytorch.loggers.WandbLogger
  save_dir: ${paths.output_dir}
  project: posenet
  name: ${name}
  offline: true
  log_model: false
