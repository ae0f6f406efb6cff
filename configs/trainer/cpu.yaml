# CPU training (the default; sized for a 2-core laptop).
defaults:
  - default

accelerator: cpu
devices: 1
precision: 32-true
