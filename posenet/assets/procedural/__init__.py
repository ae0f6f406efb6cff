"""Procedural object instances of the six NOCS categories, with a fixed train/test split.

Each category has a parametric shape family, one module each (``bottle``, ``bowl``, ``camera``,
``can``, ``laptop``, ``mug``); their docstrings tabulate the parameters and ranges:

==========  ==============================================================================
category    shape (parameters drawn uniformly from their ranges)
==========  ==============================================================================
bottle      revolved profile: foot, body with waist, shoulder, neck, cap or lip with mouth
bowl        revolved shell: flat or ringed foot, wall law ``r ~ y ** p``, rounded rim
camera      bevelled/rounded body, stepped lens toward +z, optional grip (-x) and top bump
can         revolved profile: optional bottom and top tapers, rim bead, recessed lid
laptop      bevelled base plate in the x-z plane, lid hinged along x, opened 70-130 degrees
mug         revolved shell with rounded rim, swept handle toward -x ("D" to "C" shapes)
==========  ==============================================================================

Instance ``index`` of a category is generated from ``numpy.random.default_rng([category_id,
index])``: no global seed and no hashing, so every process draws the same parameters (numpy's
seeded streams are stable across platforms) and builds the same vertices.

Convention:
    - Instances: ``NUM_INSTANCES`` per category, indices ``0 .. NUM_INSTANCES - 1``; indices up
      to ``MAX_INDEX`` can be generated.
    - Split: index ``i`` is a held-out test instance when ``i % TEST_EVERY == TEST_EVERY - 1``
      (4, 9, 14, ...), else train: 48 train and 12 test instances per category.
    - Names and ids: name ``f"{category}_{index:04d}"``, ``obj_id = 1000 * category_id + index
      + 1`` (bottle 1001..1060, bowl 2001.., camera 3001.., can 4001.., laptop 5001.., mug
      6001..), unique across categories and >= 1.
    - Frames: metres, y up (the NOCS convention); bounding-box centre at the origin except for
      the mug, whose origin is on the body axis. Symmetry from
      :func:`posenet.assets.categories.category_symmetry`.
    - ``ObjectModel.params`` holds the sampled parameters (floats, JSON-serialisable); the mug's
      include ``body_outer_radius``, beyond which from the y axis only the handle lies.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import ModuleType

import numpy as np
import trimesh

from posenet.assets.categories import category_id, category_symmetry
from posenet.assets.model import ObjectModel
from posenet.assets.procedural import bottle, bowl, camera, can, laptop, mug

__all__ = [
    "MAX_INDEX",
    "NUM_INSTANCES",
    "SPLITS",
    "TEST_EVERY",
    "build_mesh",
    "category_models",
    "instance_indices",
    "make_instance",
    "sample_parameters",
    "split_of",
]

NUM_INSTANCES: int = 60
TEST_EVERY: int = 5
MAX_INDEX: int = 998
SPLITS: tuple[str, ...] = ("train", "test", "all")

_FAMILIES: dict[str, ModuleType] = {
    "bottle": bottle,
    "bowl": bowl,
    "camera": camera,
    "can": can,
    "laptop": laptop,
    "mug": mug,
}


def _family(category: str) -> ModuleType:
    category_id(category)
    return _FAMILIES[category]


def _check_index(index: int) -> int:
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)):
        raise ValueError(f"index: expected an integer, got {type(index).__name__}")
    if not 0 <= index <= MAX_INDEX:
        raise ValueError(f"index: expected 0 <= index <= {MAX_INDEX}, got {index}")
    return int(index)


def split_of(index: int) -> str:
    """``"test"`` for every ``TEST_EVERY``-th instance index (4, 9, ...), else ``"train"``."""
    index = _check_index(index)
    return "test" if index % TEST_EVERY == TEST_EVERY - 1 else "train"


def instance_indices(split: str = "all") -> list[int]:
    """The indices among the first ``NUM_INSTANCES`` that belong to ``split``, ascending.

    Args:
        split: ``"train"``, ``"test"`` or ``"all"``.
    """
    if split not in SPLITS:
        raise ValueError(f"split: expected one of {list(SPLITS)}, got {split!r}")
    indices = range(NUM_INSTANCES)
    return [i for i in indices if split == "all" or split_of(i) == split]


def sample_parameters(category: str, rng: np.random.Generator) -> dict[str, float]:
    """Draw a parameter set of ``category``'s shape family from ``rng``.

    Args:
        category: one of the NOCS category names.
        rng: the generator to draw from.

    Returns:
        parameter name -> float (see the family's module docstring for names and ranges).
    """
    return _family(category).PARAMETERS.sample(rng)


def build_mesh(category: str, params: Mapping[str, float]) -> trimesh.Trimesh:
    """The watertight mesh of ``category`` for a parameter set, in the canonical frame, metres.

    Args:
        category: one of the NOCS category names.
        params: a parameter set as returned by :func:`sample_parameters` (extra keys ignored).
    """
    return _family(category).build(params)


def make_instance(category: str, index: int) -> ObjectModel:
    """Procedural instance ``index`` of ``category``, the same on every call.

    Args:
        category: one of ``bottle``, ``bowl``, ``camera``, ``can``, ``laptop``, ``mug``.
        index: instance index, ``0 <= index <= MAX_INDEX``; the standard set is
            ``0 .. NUM_INSTANCES - 1``.

    Returns:
        the object model with name ``f"{category}_{index:04d}"``, ``obj_id = 1000 *
        category_id + index + 1``, the category's symmetry, its split and its parameters.

    Example:
        >>> make_instance("mug", 7).name
        'mug_0007'
    """
    cid = category_id(category)
    index = _check_index(index)
    rng = np.random.default_rng([cid, index])
    params = sample_parameters(category, rng)
    return ObjectModel(
        name=f"{category}_{index:04d}",
        obj_id=1000 * cid + index + 1,
        mesh=build_mesh(category, params),
        symmetry=category_symmetry(category),
        category=category,
        split=split_of(index),
        params=params,
    )


def category_models(
    category: str, split: str = "train", count: int | None = None
) -> list[ObjectModel]:
    """The standard instances of ``category`` in ``split``, ordered by index.

    Args:
        category: one of the NOCS category names.
        split: ``"train"`` (48 instances), ``"test"`` (12) or ``"all"`` (60).
        count: keep only the first ``count`` of them; None keeps all.

    Returns:
        the object models, ascending in index.
    """
    category_id(category)
    indices = instance_indices(split)
    if count is not None:
        if isinstance(count, bool) or not isinstance(count, (int, np.integer)):
            raise ValueError(f"count: expected an integer or None, got {type(count).__name__}")
        if not 1 <= count <= len(indices):
            raise ValueError(
                f"count: expected 1 <= count <= {len(indices)} (instances in split {split!r}), "
                f"got {count}"
            )
        indices = indices[: int(count)]
    return [make_instance(category, i) for i in indices]
