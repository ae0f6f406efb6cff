# PointCoords: the object's depth points inside its mask (data.crop.labels: true) -> a PointNet
# segmentation network -> per-point object coordinates normalised by the box extents, per object;
# rigid pose by RANSAC-Umeyama on the depth, as the image model (model: coords).
defaults:
  - points_nocs
  - _self_

_target_: posenet.models.point_correspondence.PointCoords
coordinates: l1
