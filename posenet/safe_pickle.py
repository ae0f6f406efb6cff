"""Unpickling that admits NumPy arrays and plain containers only.

Unpickling runs code named by the file. :func:`load_numpy_pickle` admits only what data pickles
of NumPy arrays need: arrays, dtypes and scalars (``_reconstruct``, ``_frombuffer`` and
``scalar`` under the NumPy 1 module names ``numpy.core.*`` and the NumPy 2 ones
``numpy._core.*``, ``numpy.ndarray``, ``numpy.dtype``), the latin-1 bytes encoding of protocol-2
pickles, and plain containers (dict, list, tuple, set, str, bytes, numbers). Any other class or
function is refused before anything of it runs. The NOCS results pickles
(:mod:`posenet.metrics.nocs_pickles`) and the per-image label pickles of the NOCS datasets
(:mod:`posenet.data.nocs_reader`) are read through it.
"""

from __future__ import annotations

import io
import os
import pickle
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["MAX_ARRAY_ELEMENTS", "RefusedPickleError", "load_numpy_pickle"]


class RefusedPickleError(ValueError):
    """A pickle that is missing, unreadable, corrupt, or names a global that is not admitted;
    the message names the file (and the global)."""


def _latin1_encode(text: str, encoding: str = "latin1") -> bytes:
    # Protocol 2 spells bytes as _codecs.encode(text, "latin1"); other codecs are refused since
    # some of them (zlib, bz2) decompress and so can expand a small file without bound.
    if not isinstance(text, str) or encoding not in ("latin1", "latin-1"):
        raise pickle.UnpicklingError(f"_codecs.encode with encoding {encoding!r}")
    return text.encode("latin1")


MAX_ARRAY_ELEMENTS = 10_000_000
"""Most elements an array of a results pickle may declare (a results file holds tens of
objects per image): an array's shape is allocated before its data is read, so a few bytes could
otherwise ask for any amount of memory."""


class _NdarrayName:
    """What the name ``numpy.ndarray`` loads as: only :func:`_reconstruct` takes it (as NumPy's
    pickles do), so that a pickle cannot call ``ndarray(shape)`` itself."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        raise pickle.UnpicklingError("numpy.ndarray called directly")


def _admitted() -> dict[tuple[str, str], Callable[..., Any]]:
    # The installed NumPy's own constructors, whichever module name the writer's NumPy used.
    reconstruct = np.zeros(1).__reduce__()[0]
    frombuffer = np.zeros(1).__reduce_ex__(5)[0]
    scalar = np.float64(0).__reduce__()[0]

    def bounded_reconstruct(subtype: Any, shape: Any, dtype: Any) -> np.ndarray:
        if subtype is not _NdarrayName:
            raise pickle.UnpicklingError(f"_reconstruct of {subtype!r}")
        count = int(np.prod(np.atleast_1d(np.asarray(shape, dtype=np.int64))))
        if count > MAX_ARRAY_ELEMENTS:
            raise pickle.UnpicklingError(
                f"an array of {count} elements (at most {MAX_ARRAY_ELEMENTS} are read)"
            )
        return reconstruct(np.ndarray, shape, dtype)

    admitted: dict[tuple[str, str], Callable[..., Any]] = {
        ("numpy", "ndarray"): _NdarrayName,
        ("numpy", "dtype"): np.dtype,
        ("_codecs", "encode"): _latin1_encode,
        ("builtins", "set"): set,
        ("builtins", "frozenset"): frozenset,
        ("__builtin__", "set"): set,
        ("__builtin__", "frozenset"): frozenset,
    }
    for core in ("numpy.core", "numpy._core"):
        admitted[(f"{core}.multiarray", "_reconstruct")] = bounded_reconstruct
        admitted[(f"{core}.multiarray", "scalar")] = scalar
        # The array's elements come from the file's own buffer: bounded by the file's size.
        admitted[(f"{core}.numeric", "_frombuffer")] = frombuffer
    return admitted


_ADMITTED = _admitted()


class _Refused(pickle.UnpicklingError):
    """A global the restricted unpickler does not admit; carries its dotted name."""

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self.name = name


class _RestrictedUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        admitted = _ADMITTED.get((module, name))
        if admitted is None:
            raise _Refused(f"{module}.{name}")
        return admitted


def load_numpy_pickle(path: str | os.PathLike) -> Any:
    """Unpickle ``path`` admitting only NumPy arrays, dtypes, scalars and plain containers.

    Args:
        path: a pickle file.

    Returns:
        the unpickled object.

    Raises:
        RefusedPickleError: (a ValueError) a missing or unreadable file, a corrupt pickle, or a
            pickle naming any other class or function (the message names the file and it;
            nothing of it has run).
    """
    path = Path(path)
    if not path.is_file():
        raise RefusedPickleError(f"no pickle file at {path}")
    try:
        data = path.read_bytes()
    except OSError as error:
        raise RefusedPickleError(f"cannot read {path}: {error}") from None
    # latin-1 decodes Python 2 str (NumPy's array state in Python 2 pickles) byte for byte.
    unpickler = _RestrictedUnpickler(io.BytesIO(data), encoding="latin1")
    try:
        return unpickler.load()
    except _Refused as error:
        raise RefusedPickleError(
            f"{path} refers to {error.name}, which is not loaded (only NumPy arrays, dtypes, "
            "scalars and plain containers are)"
        ) from None
    except Exception as error:  # a corrupt pickle raises any of a dozen types
        raise RefusedPickleError(
            f"{path} is not a readable pickle ({type(error).__name__}: {error})"
        ) from None
