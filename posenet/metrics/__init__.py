"""Evaluation metrics.

- :mod:`posenet.metrics.pose`: rotation and translation errors with symmetry, ADD, ADD-S,
  ADD(-S) recall and AUC, n deg m cm accuracy.
- :mod:`posenet.metrics.bop`: BOP's MSSD, MSPD and VSD, their recalls and AR, the BOP results CSV.
- :mod:`posenet.metrics.nocs_map`: the NOCS benchmark (3D IoU and pose mAP, exact or legacy)
  and its predictions JSON.
- :mod:`posenet.metrics.nocs_pickles`: the published per-image NOCS results pickles, read with a
  restricted unpickler, and written in the same format.
- :mod:`posenet.metrics.pose_accuracy`: a torchmetrics metric for validation during training.
"""
