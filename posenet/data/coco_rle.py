"""COCO run-length encoding (RLE) of binary masks: the ``segmentation`` of COCO and BOP files.

An RLE is a dict ``{"size": [h, w], "counts": ...}``. The mask is read in column-major order
(down the first column, then the next, as COCO's ``maskApi``), and ``counts`` are the lengths of
the alternating runs of 0 and 1, starting with a (possibly empty) run of 0; they sum to
``h * w``. ``counts`` comes in two forms:

- uncompressed: a list of non-negative ints (COCO's ``iscrowd`` annotations, BOP's default
  detections);
- compressed: a string (pycocotools' ``encode``; bytes are accepted too). Each count is written
  in 5-bit groups, least significant first, one character per group: ``chr(48 + g)``, where
  the group ``g`` has the 0x20 bit set when more groups follow, and the 0x10 bit of the last
  group is the sign (two's complement), as in LEB128 with 6-bit characters. From the fourth
  count on (index 3 and later), the string stores the difference to the count two places
  before (the previous run of the same value), which may be negative.

:func:`rle_to_mask` decodes both forms, :func:`mask_to_rle` encodes either, :func:`rle_counts`
checks an RLE and returns its counts without building the mask.

Example:
    >>> mask = np.array([[0, 1, 1], [1, 1, 0]], dtype=bool)
    >>> mask_to_rle(mask)  # columns [0, 1], [1, 1], [1, 0]
    {'size': [2, 3], 'counts': [1, 4, 1]}
    >>> mask_to_rle(mask, compressed=True)
    {'size': [2, 3], 'counts': '141'}
    >>> bool(np.array_equal(rle_to_mask({"size": [2, 3], "counts": "141"}), mask))
    True
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = [
    "decode_counts_string",
    "encode_counts_string",
    "mask_to_rle",
    "rle_counts",
    "rle_to_mask",
]

_OFFSET = 48
"""Characters of the compressed form are ``chr(48 + group)``, '0' to 'o'."""
_MORE = 0x20
_SIGN = 0x10
_GROUP = 0x1F


def encode_counts_string(counts: Sequence[int]) -> str:
    """COCO's compressed string of run lengths (module docstring).

    Args:
        counts: non-negative run lengths.

    Returns:
        the string, ASCII characters '0' to 'o'.

    Raises:
        ValueError: a negative or non-integer count.

    Example:
        >>> encode_counts_string([100, 3, 98, 5])  # 100 in two groups; the last as 5 - 3
        'T33R32'
        >>> encode_counts_string([5, 10, 2, 1])  # the last as 1 - 10 = -9
        '5:2G'
    """
    values = _checked_counts(counts, "counts")
    characters = []
    for i, count in enumerate(values):
        x = count - values[i - 2] if i > 2 else count
        more = True
        while more:
            group = x & _GROUP
            x >>= 5
            more = x != -1 if group & _SIGN else x != 0
            if more:
                group |= _MORE
            characters.append(chr(group + _OFFSET))
    return "".join(characters)


def decode_counts_string(text: str | bytes, name: str = "counts") -> list[int]:
    """The run lengths of COCO's compressed string (module docstring).

    Args:
        text: the compressed counts.
        name: what to call ``text`` in messages.

    Returns:
        the run lengths, non-negative.

    Raises:
        ValueError: a character outside '0' to 'o', a string that ends inside a count, or a
            count that decodes to a negative run length.

    Example:
        >>> decode_counts_string("T33R32")
        [100, 3, 98, 5]
    """
    if isinstance(text, bytes):
        try:
            text = text.decode("ascii")
        except UnicodeDecodeError:
            raise ValueError(f"{name}: expected ASCII characters '0' to 'o', got bytes") from None
    if not isinstance(text, str):
        raise ValueError(f"{name}: expected a string, got {type(text).__name__}")
    counts: list[int] = []
    x = shift = 0
    more = False
    for position, character in enumerate(text):
        group = ord(character) - _OFFSET
        if not 0 <= group < 64:
            raise ValueError(
                f"{name}: character {position} is {character!r}; the compressed form uses '0' "
                "to 'o' only"
            )
        x |= (group & _GROUP) << shift
        shift += 5
        more = bool(group & _MORE)
        if more:
            continue
        if group & _SIGN:
            x |= -1 << shift  # sign extension of the last group
        if len(counts) > 2:
            x += counts[-2]
        if x < 0:
            raise ValueError(
                f"{name}: count {len(counts)} decodes to a negative run length {x} (at "
                f"character {position})"
            )
        counts.append(x)
        x = shift = 0
    if more:
        raise ValueError(
            f"{name}: the string ends inside a count (its last character has 0x20 set)"
        )
    return counts


def _checked_counts(counts: Any, name: str) -> list[int]:
    if isinstance(counts, str | bytes) or not isinstance(counts, Sequence | np.ndarray):
        raise ValueError(f"{name}: expected a list of run lengths, got {type(counts).__name__}")
    values = []
    for i, count in enumerate(counts):
        if isinstance(count, bool) or not isinstance(count, int | np.integer) or count < 0:
            raise ValueError(
                f"{name}: expected non-negative integer run lengths, item {i} is {count!r}"
            )
        values.append(int(count))
    return values


def rle_counts(rle: Any, name: str = "rle") -> tuple[list[int], tuple[int, int]]:
    """Check a COCO RLE and return its run lengths and its mask size.

    Args:
        rle: ``{"size": [h, w], "counts": list or compressed string}``.
        name: what to call ``rle`` in messages (e.g. ``"segmentation"``).

    Returns:
        ``(counts, (h, w))``: the run lengths (decompressed), which sum to ``h * w``.

    Raises:
        ValueError: naming ``name`` and the field: not a dict, a missing or malformed ``size`` or
            ``counts``, or counts that do not sum to ``h * w``.
    """
    if not isinstance(rle, Mapping):
        raise ValueError(
            f"{name}: expected a COCO RLE dict with 'size' and 'counts', got {type(rle).__name__}"
        )
    missing = [key for key in ("size", "counts") if key not in rle]
    if missing:
        raise ValueError(f"{name}: missing {missing}; a COCO RLE has 'size' [h, w] and 'counts'")
    size = rle["size"]
    if (
        not isinstance(size, Sequence)
        or isinstance(size, str)
        or len(size) != 2
        or any(isinstance(v, bool) or not isinstance(v, int) or v < 0 for v in size)
    ):
        raise ValueError(
            f"{name}.size: expected [height, width] as two integers >= 0, got {size!r}"
        )
    height, width = int(size[0]), int(size[1])
    raw = rle["counts"]
    if isinstance(raw, str | bytes):
        counts = decode_counts_string(raw, f"{name}.counts")
    else:
        counts = _checked_counts(raw, f"{name}.counts")
    total = sum(counts)
    if total != height * width:
        raise ValueError(
            f"{name}.counts: the run lengths sum to {total}, expected height x width = "
            f"{height} x {width} = {height * width}"
        )
    return counts, (height, width)


def rle_to_mask(rle: Any, name: str = "rle") -> np.ndarray:
    """The binary mask of a COCO RLE, either form (module docstring).

    Args:
        rle: ``{"size": [h, w], "counts": list or compressed string}``.
        name: what to call ``rle`` in messages.

    Returns:
        the mask, (h, w) bool.

    Raises:
        ValueError: a malformed RLE (:func:`rle_counts`).

    Example:
        >>> rle_to_mask({"size": [2, 2], "counts": [1, 2, 1]}).astype(int).tolist()
        [[0, 1], [1, 0]]
    """
    counts, (height, width) = rle_counts(rle, name)
    values = (np.arange(len(counts)) % 2).astype(bool)
    flat = np.repeat(values, counts)
    # Column-major: the flat runs go down the columns.
    return np.ascontiguousarray(flat.reshape(width, height).T)


def mask_to_rle(mask: np.ndarray, compressed: bool = False) -> dict[str, Any]:
    """The COCO RLE of a binary mask.

    Args:
        mask: (h, w), nonzero where the object is.
        compressed: counts as COCO's compressed string instead of a list of ints.

    Returns:
        ``{"size": [h, w], "counts": ...}``, JSON-ready.

    Raises:
        ValueError: ``mask`` is not two-dimensional.
    """
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise ValueError(f"mask: expected shape (H, W), got {mask.shape}")
    height, width = mask.shape
    flat = mask.T.reshape(-1).astype(bool)
    if flat.size == 0:
        counts: list[int] = []
    else:
        # Run boundaries, with an empty first run of 0 when the mask starts with a 1.
        changes = np.flatnonzero(flat[1:] != flat[:-1]) + 1
        edges = np.concatenate([[0], changes, [flat.size]])
        counts = np.diff(edges).tolist()
        if flat[0]:
            counts.insert(0, 0)
    return {
        "size": [int(height), int(width)],
        "counts": encode_counts_string(counts) if compressed else [int(c) for c in counts],
    }
