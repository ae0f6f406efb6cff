# Zhou et al.'s auto-encoder: MLP 9-128-128-128-D with LeakyReLU, the same matrix loss for every
# representation (model.rotation), Adam 1e-3 with cosine decay.
_target_: posenet.models.rotation_autoencoder.RotationAutoencoder
rotation: rot6d
loss: chordal
hidden: [128, 128, 128]
negative_slope: 0.01
optimization:
  optimizer: adam
  lr: 1.0e-3
  weight_decay: 0.0
  scheduler: cosine
  warmup_steps: 0
