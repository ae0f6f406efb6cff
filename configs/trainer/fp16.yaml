# One GPU with float16 mixed precision and loss scaling (older GPUs).
defaults:
  - gpu

precision: 16-mixed
