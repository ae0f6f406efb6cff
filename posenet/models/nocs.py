"""Nocs: category-level NOCS maps (Wang et al., CVPR 2019).

Each of the six categories has its own output channels: a visible-mask logit and NOCS
coordinates ``(p - center) / diagonal + 0.5``, regressed (L1) or classified into 32 bins per axis
(as NOCS). For symmetric categories (bottle, bowl, can: symmetric about y) the coordinate loss is
the minimum over the ground truth rotated about y in 6 steps of 60 degrees: the dataset supplies
those rotations as ``symmetry_transforms`` (``Symmetry.transforms(6)``), and rotating the object
about its y axis maps a NOCS coordinate ``q - 0.5`` to ``Ry (q - 0.5)`` because the box centre lies
on the axis. The pose ``(scale, R, t)`` is fitted with RANSAC-Umeyama to the back-projected depth
(SPD's corrected RANSAC); ``scale`` estimates the box diagonal of an unseen instance.
See :mod:`posenet.models.dense_correspondence` for the network, losses and batch keys.
"""

from __future__ import annotations

from posenet.models.dense_correspondence import DenseCorrespondence

__all__ = ["Nocs"]


class Nocs(DenseCorrespondence):
    """Crop + category -> visible mask and NOCS map -> similarity pose.

    Args: as :class:`~posenet.models.dense_correspondence.DenseCorrespondence`; ``num_classes``
    is 6 for the NOCS categories (``class_index`` = category id - 1).
    """

    frame = "nocs"

    def __init__(
        self, num_classes: int = 6, coordinates: str = "bins", bins: int = 32, **kwargs
    ) -> None:
        super().__init__(num_classes=num_classes, coordinates=coordinates, bins=bins, **kwargs)
