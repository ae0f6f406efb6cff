"""DenseCoords: instance-level dense object coordinates (GDR-Net / CDPN style).

Each known object has its own output channels: a visible-mask logit and its object coordinates
normalised by the extent of its bounding box, ``(p - center) / extents + 0.5`` per axis, regressed
with an L1 loss on visible pixels or classified into bins per axis (64 in GDR-Net). A rigid pose
is fitted with RANSAC-Umeyama to the back-projected depth of the crop. See
:mod:`posenet.models.dense_correspondence` for the network, losses and batch keys.
"""

from __future__ import annotations

from posenet.models.dense_correspondence import DenseCorrespondence

__all__ = ["DenseCoords"]


class DenseCoords(DenseCorrespondence):
    """Crop -> visible mask and extent-normalised object coordinates -> rigid pose.

    Args: as :class:`~posenet.models.dense_correspondence.DenseCorrespondence`; ``num_classes``
    is the number of known objects (the crop's ``class_index`` selects its outputs).
    """

    frame = "extent"
