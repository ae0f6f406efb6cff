# Shared by every trainer variant; experiments set max_steps and the validation interval.
_target_: lightning.pytorch.Trainer
default_root_dir: ${paths.output_dir}
max_steps: 1000
max_epochs: -1
val_check_interval: null
check_val_every_n_epoch: 1
log_every_n_steps: 50
num_sanity_val_steps: 0
gradient_clip_val: null
deterministic: false
benchmark: false
# Checkpoints are written to a temporary name and renamed: a killed run never leaves a
# truncated last.ckpt.
plugins:
  - _target_: posenet.models.checkpointing.AtomicCheckpointIO
