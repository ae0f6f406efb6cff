# Nocs: crop + category -> visible mask + NOCS map in 32 bins per axis (as NOCS), per category,
# at half the crop resolution; the loss of bottles, bowls and cans is the minimum over 6 rotations
# about y; similarity pose by RANSAC-Umeyama on the depth.
defaults:
  - coords
  - _self_

_target_: posenet.models.nocs.Nocs
coordinates: bins
bins: 32
