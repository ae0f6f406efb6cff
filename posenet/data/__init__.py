"""posenet.data: synthetic dataset generation, on-disk formats (native, NOCS, BOP) and Datasets.

The names below are imported on first use, so that ``python -m posenet.data.generate`` and its
worker processes do not pay for importing torch:

- :class:`SceneDataset` (posenet.data.dataset): native, NOCS (CAMERA, REAL275) or BOP scenes as a
  torch Dataset;
- :func:`generate_dataset` (posenet.data.generate): render a dataset from a config;
- :func:`load_dataset_config` (posenet.data.generate): a configs/dataset/*.yaml as a dict;
- :func:`export_bop` (posenet.data.bop_export), :func:`export_nocs` (posenet.data.nocs_export).
"""

from importlib import import_module

__all__ = ["SceneDataset", "export_bop", "export_nocs", "generate_dataset", "load_dataset_config"]

_HOMES = {
    "SceneDataset": "posenet.data.dataset",
    "export_bop": "posenet.data.bop_export",
    "export_nocs": "posenet.data.nocs_export",
    "generate_dataset": "posenet.data.generate",
    "load_dataset_config": "posenet.data.generate",
}


def __getattr__(name: str):
    if name in _HOMES:
        return getattr(import_module(_HOMES[name]), name)
    raise AttributeError(f"module 'posenet.data' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
