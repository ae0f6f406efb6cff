"""Atomic file writing: a file on disk is either absent, its previous version or complete.

Every writer in posenet goes through this module. The content is written to a temporary file in
the destination's directory (so the rename cannot cross file systems) and moved onto the
destination with ``os.replace``, which is atomic on POSIX and Windows. A write that raises removes
its temporary file; a killed process may leave a hidden ``.<name>.<random>.tmp`` behind, never a
half-written destination.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_destination", "write_atomic"]


@contextmanager
def atomic_destination(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path to write ``path``'s content to; renamed onto ``path`` on success.

    For writers that need a file name rather than bytes (zip archives, library save functions).
    The temporary file exists (empty) when the block starts; if the block raises, it is deleted
    and ``path`` is left as it was.

    Args:
        path: destination; its parent directory is created when missing.

    Yields:
        the temporary path, in the same directory as ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(handle)
    tmp = Path(name)
    try:
        yield tmp
        # mkstemp creates the file readable by its owner only; give it ordinary permissions.
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_atomic(path: str | os.PathLike, data: bytes | str) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same directory and a rename.

    Args:
        path: destination; its parent directory is created when missing.
        data: the bytes, or text (written as UTF-8).

    Returns:
        the destination path.
    """
    path = Path(path)
    payload = data.encode("utf-8") if isinstance(data, str) else data
    with atomic_destination(path) as tmp:
        tmp.write_bytes(payload)
    return path
