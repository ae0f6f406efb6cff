# Several GPUs (trainer.devices) on one or more nodes (trainer.num_nodes) with Lightning's DDP.
# Batch size is per process; metrics reduce across processes (torchmetrics).
defaults:
  - default

accelerator: gpu
devices: auto
num_nodes: 1
strategy: ddp
sync_batchnorm: true
precision: 32-true
benchmark: true
use_distributed_sampler: true
