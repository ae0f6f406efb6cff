# Rotations sampled uniformly on SO(3) in memory (rotation_sanity): a batch per step from the
# run's seed, and fixed validation and test sets from test_seed, shared by every run.
_target_: posenet.data.rotation_datamodule.RotationDataModule
batch_size: 256
train_batches: ${trainer.max_steps}
val_size: 2048
test_size: 50000
seed: ${seed}
test_seed: 2019
eval_batch_size: 10000
