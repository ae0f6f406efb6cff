"""Object assets: the object model, NOCS categories, procedural instances and mesh import.

- :class:`ObjectModel` (:mod:`posenet.assets.model`): a mesh in its canonical frame with name,
  id, symmetry, category, split and NOCS normalisation.
- :mod:`posenet.assets.categories`: the six NOCS categories, their ids and symmetries.
- :mod:`posenet.assets.procedural`: deterministic procedural instances of every category with
  a fixed train/test split.
- :mod:`posenet.assets.mesh_import`: mesh files, mesh folders and BOP ``models/`` folders.
"""

from posenet.assets.categories import (
    CATEGORIES,
    CATEGORY_IDS,
    SYMMETRIC_CATEGORIES,
    category_id,
    category_symmetry,
)
from posenet.assets.mesh_import import (
    MeshFileError,
    MissingMeshFileError,
    load_bop_models,
    load_mesh,
    load_mesh_folder,
    write_bop_models,
)
from posenet.assets.model import ObjectModel
from posenet.assets.procedural import NUM_INSTANCES, category_models, make_instance

__all__ = [
    "CATEGORIES",
    "CATEGORY_IDS",
    "NUM_INSTANCES",
    "SYMMETRIC_CATEGORIES",
    "MeshFileError",
    "MissingMeshFileError",
    "ObjectModel",
    "category_id",
    "category_models",
    "category_symmetry",
    "load_bop_models",
    "load_mesh",
    "load_mesh_folder",
    "make_instance",
    "write_bop_models",
]
