"""The files a training run leaves in its directory for the reports to read.

A run directory holds ``config.yaml`` (the resolved configuration of the run) and, for the
rotation experiments, ``test_errors.npz`` with one rotation error per test sample::

    errors     float64 (N,)  geodesic rotation error of each test sample, radians
    gt_angles  float64 (N,)  rotation angle of each ground-truth rotation, radians

Every file is written atomically (:func:`posenet.atomic_io.write_atomic`), so an interrupted run
never leaves a half-written file that a report would read.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf

from posenet.atomic_io import write_atomic

__all__ = [
    "CONFIG_FILE",
    "TEST_ERRORS_FILE",
    "save_run_config",
    "load_run_config",
    "save_test_errors",
    "load_test_errors",
]

CONFIG_FILE = "config.yaml"
TEST_ERRORS_FILE = "test_errors.npz"


def save_run_config(config: DictConfig, path: str | os.PathLike) -> Path:
    """Write the run's configuration, with every interpolation resolved, as YAML."""
    return write_atomic(path, OmegaConf.to_yaml(config, resolve=True))


def load_run_config(path: str | os.PathLike) -> DictConfig:
    """Read a run's ``config.yaml``; a missing or unreadable file raises ValueError naming it."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"config: no run configuration at {path}")
    try:
        config = OmegaConf.load(path)
    except Exception as error:  # noqa: BLE001 - any parse failure means a corrupt file
        raise ValueError(f"config: cannot read {path}: {error}") from error
    if not isinstance(config, DictConfig):
        raise ValueError(f"config: expected a mapping in {path}, got {type(config).__name__}")
    return config


def save_test_errors(path: str | os.PathLike, errors: np.ndarray, gt_angles: np.ndarray) -> Path:
    """Write per-sample rotation errors and ground-truth angles (radians) to an npz file.

    Args:
        path: destination, normally ``<run dir>/test_errors.npz``.
        errors: rotation error of each test sample, radians, shape (N,).
        gt_angles: rotation angle of each ground-truth rotation, radians, shape (N,).
    """
    errors = np.asarray(errors, dtype=np.float64).reshape(-1)
    gt_angles = np.asarray(gt_angles, dtype=np.float64).reshape(-1)
    if errors.shape != gt_angles.shape or errors.size == 0:
        raise ValueError(
            f"errors, gt_angles: expected two non-empty arrays of the same length, "
            f"got {errors.shape} and {gt_angles.shape}"
        )
    buffer = io.BytesIO()
    np.savez(buffer, errors=errors, gt_angles=gt_angles)
    return write_atomic(path, buffer.getvalue())


def load_test_errors(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read ``(errors, gt_angles)`` (radians, shape (N,)) written by :func:`save_test_errors`."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"test errors: no file at {path}")
    try:
        with np.load(path) as data:
            errors = np.asarray(data["errors"], dtype=np.float64)
            gt_angles = np.asarray(data["gt_angles"], dtype=np.float64)
    except Exception as error:  # noqa: BLE001 - zip, pickle or key errors all mean corrupt
        raise ValueError(f"test errors: cannot read {path}: {error}") from error
    if errors.ndim != 1 or errors.shape != gt_angles.shape or errors.size == 0:
        raise ValueError(
            f"test errors: expected 'errors' and 'gt_angles' of the same length (N,) in {path}, "
            f"got {errors.shape} and {gt_angles.shape}"
        )
    if not (np.all(np.isfinite(errors)) and np.all(np.isfinite(gt_angles))):
        raise ValueError(f"test errors: NaN or infinite values in {path}")
    return errors, gt_angles
