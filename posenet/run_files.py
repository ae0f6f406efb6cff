"""Run directories: their names, who owns one, and the files a run leaves in it.

A run directory (of ``train.py`` or ``eval.py``) holds ``config.yaml`` (the resolved
configuration of the run) and, for the rotation experiments, ``test_errors.npz`` with one
rotation error per test sample::

    errors     float64 (N,)  geodesic rotation error of each test sample, radians
    gt_angles  float64 (N,)  rotation angle of each ground-truth rotation, radians

Every file is written atomically (:func:`posenet.atomic_io.write_atomic`), so an interrupted run
never leaves a half-written file that a report would read.

One run, one directory: the default names (configs/hydra, :func:`unique_run_name`) are the start
time to the microsecond and the process id, ``2025-01-31_12-00-00.123456-4242``, so they sort by
time and two processes never share one. A run claims its directory by creating ``config.yaml``
exclusively (:func:`claim_run_directory`), so a directory that already holds another run's files,
or that another process claimed a moment earlier, is refused instead of mixed.
"""

from __future__ import annotations

import errno
import io
import os
import tempfile
from datetime import datetime
from pathlib import Path
from typing import NoReturn

import numpy as np
from omegaconf import DictConfig, OmegaConf

from posenet.atomic_io import write_atomic

__all__ = [
    "CONFIG_FILE",
    "METRICS_FILE",
    "RUN_FILES",
    "RUN_NAME_TIME_FORMAT",
    "TEST_ERRORS_FILE",
    "claim_run_directory",
    "register_run_name_resolver",
    "discard_unused_run_directory",
    "exit_refused",
    "unique_run_name",
    "save_run_config",
    "load_run_config",
    "save_test_errors",
    "load_test_errors",
]

CONFIG_FILE = "config.yaml"
TEST_ERRORS_FILE = "test_errors.npz"
METRICS_FILE = "metrics.json"
RUN_FILES: tuple[str, ...] = (CONFIG_FILE, METRICS_FILE, TEST_ERRORS_FILE)
"""Files that mark a directory as a run's: train.py and eval.py refuse a directory holding one."""
RUN_NAME_TIME_FORMAT = "%Y-%m-%d_%H-%M-%S.%f"
"""strftime format of the time part of a run directory's name (configs/hydra/default.yaml)."""


def unique_run_name(now: datetime | None = None) -> str:
    """A run directory name: ``<start time to the microsecond>-<process id>``.

    The name sorts by start time (zero-padded fields) and differs between two processes even
    when they start in the same microsecond. configs/hydra/default.yaml spells the same name
    with ``${now:...}`` and the ``pid`` resolver of :func:`register_run_name_resolver`.
    """
    return f"{(now or datetime.now()).strftime(RUN_NAME_TIME_FORMAT)}-{os.getpid()}"


def register_run_name_resolver() -> None:
    """Register the OmegaConf resolver ``${pid:}`` (this process's id) that the run directory
    names of configs/hydra/default.yaml use; entry points call it before Hydra starts."""
    OmegaConf.register_new_resolver("pid", os.getpid, use_cache=True, replace=True)


def _run_files_in(directory: Path) -> list[str]:
    return [name for name in RUN_FILES if (directory / name).exists()]


def _create_exclusively(path: Path, text: str) -> bool:
    """Write ``text`` to ``path`` atomically unless ``path`` exists; False when it does.

    The content goes to a temporary file that is hard-linked to ``path``: the link fails when
    ``path`` exists, so of two processes claiming one name exactly one succeeds, and a reader
    never sees a half-written file.
    """
    handle, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    tmp = Path(name)
    try:
        with os.fdopen(handle, "w", encoding="utf-8") as file:
            file.write(text)
        os.chmod(tmp, 0o644)
        try:
            os.link(tmp, path)
        except FileExistsError:
            return False
        except OSError as error:
            # File systems without hard links (FAT, some network mounts): check, then rename;
            # only the simultaneous start of two runs in one directory is no longer caught.
            if error.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EXDEV):
                raise
            if path.exists():
                return False
            os.replace(tmp, path)
        return True
    finally:
        tmp.unlink(missing_ok=True)


def claim_run_directory(
    config: DictConfig,
    directory: str | os.PathLike,
    *,
    option: str = "paths.output_dir",
    resuming: bool = False,
) -> Path:
    """Make ``directory`` this run's: create it and write ``config.yaml`` into it, refusing a
    directory that holds another run's files.

    Args:
        config: the run's configuration, written with every interpolation resolved.
        directory: the run directory (created with its parents).
        option: the option that chose ``directory``, named in the refusal.
        resuming: the run continues the one that owns ``directory`` (``train.py`` with a
            ``ckpt_path`` inside it): its ``config.yaml`` is replaced, nothing is refused.

    Returns:
        the path of the ``config.yaml`` written.

    Raises:
        ValueError: ``directory`` holds one of :data:`RUN_FILES` of another run (or another
            process claimed it first), naming the directory and the files.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / CONFIG_FILE
    text = OmegaConf.to_yaml(config, resolve=True)
    if resuming:
        return write_atomic(path, text)
    if not _run_files_in(directory) and _create_exclusively(path, text):
        return path
    found = ", ".join(_run_files_in(directory))
    raise ValueError(
        f"{option}: {directory} already holds another run ({found}); "
        "choose a new directory (the default is unique per run), or resume that run with a "
        "ckpt_path inside it"
    )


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


def discard_unused_run_directory(directory: str | os.PathLike | None = None) -> bool:
    """Remove a run directory that holds nothing but Hydra's bookkeeping.

    Hydra makes the run directory, its ``.hydra/`` and the job's log before the entry point
    runs; a run refused before any work removes them, so that a refusal leaves nothing behind.
    Anything else in the directory (a config.yaml, checkpoints, metrics) keeps it.

    Args:
        directory: the run directory; None: the running Hydra job's (nothing outside one).

    Returns:
        whether the directory was removed.
    """
    import shutil

    if directory is None:
        from hydra.core.hydra_config import HydraConfig

        if not HydraConfig.initialized():
            return False
        directory = HydraConfig.get().runtime.output_dir
    directory = Path(directory)
    if not directory.is_dir():
        return False
    entries = list(directory.iterdir())
    own = all(
        (entry.name == ".hydra" and entry.is_dir()) or (entry.suffix == ".log" and entry.is_file())
        for entry in entries
    )
    if not own:
        return False
    shutil.rmtree(directory)
    return True


def exit_refused(program: str, error: BaseException) -> NoReturn:
    """End an entry point that refused its input: the message on one line of stderr, the
    directory Hydra made for the run removed (:func:`discard_unused_run_directory`), exit
    status 2. The traceback of where the refusal was found adds nothing to a message that names
    the option or file."""
    import sys

    print(f"{program}: {error}", file=sys.stderr)
    discard_unused_run_directory()
    sys.exit(2)
