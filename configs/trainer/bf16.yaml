# One GPU with bfloat16 mixed precision (Ampere or newer). For several GPUs:
# trainer=ddp trainer.precision=bf16-mixed.
defaults:
  - gpu

precision: bf16-mixed
