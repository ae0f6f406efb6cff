"""The six NOCS categories: their ids, names and symmetries.

Convention:
    Ids and order are those of NOCS (CAMERA / REAL275): 1 bottle, 2 bowl, 3 camera, 4 can,
    5 laptop, 6 mug. Canonical frames: y up; openings of bowls, mugs, cans and bottles toward +y;
    mug handle toward -x; laptop hinge along x with the base in the x-z plane; camera lens toward
    +z. Bottle, bowl and can are symmetric about y. The mug is symmetric about y only when its
    handle is not visible, which depends on the image, so its model symmetry is none and the
    per-image ``handle_visible`` flag decides.
"""

from __future__ import annotations

from posenet.geometry.symmetry import Symmetry

__all__ = ["CATEGORIES", "CATEGORY_IDS", "SYMMETRIC_CATEGORIES", "category_id", "category_symmetry"]

CATEGORIES: dict[int, str] = {1: "bottle", 2: "bowl", 3: "camera", 4: "can", 5: "laptop", 6: "mug"}
CATEGORY_IDS: dict[str, int] = {name: cid for cid, name in CATEGORIES.items()}
SYMMETRIC_CATEGORIES: frozenset[str] = frozenset({"bottle", "bowl", "can"})


def category_id(name: str) -> int:
    """The NOCS id of a category name; raises ValueError listing the valid names."""
    try:
        return CATEGORY_IDS[name]
    except KeyError:
        raise ValueError(
            f"category: unknown name {name!r}; expected one of {sorted(CATEGORY_IDS)}"
        ) from None


def category_symmetry(name: str) -> Symmetry:
    """The model symmetry of a category: continuous about y for bottle, bowl and can."""
    category_id(name)
    return Symmetry.about_axis((0.0, 1.0, 0.0)) if name in SYMMETRIC_CATEGORIES else Symmetry.none()
