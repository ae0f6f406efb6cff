"""COCO RLE: both counts forms against hand-made masks and strings, round trips, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from posenet.data.coco_rle import (
    decode_counts_string,
    encode_counts_string,
    mask_to_rle,
    rle_counts,
    rle_to_mask,
)


def _column_major_runs(mask: np.ndarray) -> list[int]:
    """An independent encoder: walk the pixels down each column and count the runs."""
    runs, value, length = [], False, 0
    for col in range(mask.shape[1]):
        for row in range(mask.shape[0]):
            pixel = bool(mask[row, col])
            if pixel != value:
                runs.append(length)
                value, length = pixel, 0
            length += 1
    runs.append(length)
    return runs


# A 3 x 4 mask; down the columns: 0 1 1 | 1 0 0 | 0 0 0 | 1 1 1 -> runs 1, 3, 5, 3.
HAND_MASK = np.array(
    [
        [0, 1, 0, 1],
        [1, 0, 0, 1],
        [1, 0, 0, 1],
    ],
    dtype=bool,
)
HAND_COUNTS = [1, 3, 5, 3]
# '1', '3', '5', then the fourth count as its difference to the second: 3 - 3 = 0 -> '0'.
HAND_STRING = "1350"


def test_a_hand_made_mask_decodes_from_both_forms():
    for counts in (HAND_COUNTS, HAND_STRING, HAND_STRING.encode()):
        mask = rle_to_mask({"size": [3, 4], "counts": counts})
        assert mask.dtype == bool and mask.shape == (3, 4)
        np.testing.assert_array_equal(mask, HAND_MASK)


def test_a_hand_made_mask_encodes_to_both_forms():
    assert mask_to_rle(HAND_MASK) == {"size": [3, 4], "counts": HAND_COUNTS}
    assert mask_to_rle(HAND_MASK, compressed=True) == {"size": [3, 4], "counts": HAND_STRING}
    assert _column_major_runs(HAND_MASK) == HAND_COUNTS


def test_a_mask_that_starts_with_the_object_has_an_empty_first_run():
    mask = np.array([[1, 0], [1, 1]], dtype=bool)  # columns 1 1 | 0 1
    assert mask_to_rle(mask)["counts"] == [0, 2, 1, 1]
    np.testing.assert_array_equal(rle_to_mask({"size": [2, 2], "counts": [0, 2, 1, 1]}), mask)
    # '0', '2', '1', then 1 - 2 = -1: group 31 (sign bit set, no continuation) -> chr(79) 'O'.
    assert encode_counts_string([0, 2, 1, 1]) == "021O"
    np.testing.assert_array_equal(rle_to_mask({"size": [2, 2], "counts": "021O"}), mask)


def test_long_runs_take_several_characters_and_differences_may_be_negative():
    # 100 = 3 * 32 + 4: groups 4 (with the continuation bit: 36 -> 'T') and 3 ('3').
    # 98 = 3 * 32 + 2 -> 'R3'; the fourth count 5 is stored as 5 - 3 = 2 -> '2'.
    assert encode_counts_string([100, 3, 98, 5]) == "T33R32"
    mask = rle_to_mask({"size": [2, 103], "counts": "T33R32"})
    flat = mask.T.reshape(-1)
    assert set(np.flatnonzero(flat)) == {100, 101, 102, 201, 202, 203, 204, 205}
    # -9 as the fourth count's difference (1 - 10): group 23 -> 'G'.
    assert encode_counts_string([5, 10, 2, 1]) == "5:2G"
    assert decode_counts_string("5:2G") == [5, 10, 2, 1]
    # Differences continue from the fourth count on: each against the count two places before.
    counts = [7, 40, 3, 35, 900, 2, 0, 1]
    assert decode_counts_string(encode_counts_string(counts)) == counts


@pytest.mark.parametrize("seed", range(4))
def test_random_masks_round_trip_and_match_the_independent_encoder(seed):
    rng = np.random.default_rng(seed)
    shape = tuple(int(v) for v in rng.integers(1, 40, size=2))
    # Blobs rather than noise, so that runs are long and the differences vary in sign.
    mask = rng.random(shape) < 0.5
    mask[: shape[0] // 2, : shape[1] // 3] = True
    for compressed in (False, True):
        rle = mask_to_rle(mask, compressed=compressed)
        np.testing.assert_array_equal(rle_to_mask(rle), mask)
        counts, size = rle_counts(rle)
        assert counts == _column_major_runs(mask) and size == shape


def test_empty_and_full_masks():
    empty, full = np.zeros((3, 5), bool), np.ones((3, 5), bool)
    assert mask_to_rle(empty)["counts"] == [15]
    assert mask_to_rle(full)["counts"] == [0, 15]
    for mask in (empty, full):
        np.testing.assert_array_equal(rle_to_mask(mask_to_rle(mask, compressed=True)), mask)
    assert rle_to_mask({"size": [0, 0], "counts": []}).shape == (0, 0)


@pytest.mark.parametrize(
    "rle, message",
    [
        ([1, 2], "segmentation: expected a COCO RLE dict"),
        ({"counts": [4]}, r"segmentation: missing \['size'\]"),
        ({"size": [2], "counts": [4]}, "segmentation.size: expected"),
        ({"size": [2, -2], "counts": [4]}, "segmentation.size: expected"),
        ({"size": [2, 2], "counts": [1, 2]}, "sum to 3, expected height x width = 2 x 2 = 4"),
        ({"size": [2, 2], "counts": [1, -1, 4]}, "non-negative integer run lengths, item 1"),
        ({"size": [2, 2], "counts": [1.5, 2.5]}, "non-negative integer run lengths, item 0"),
        ({"size": [2, 2], "counts": 4}, "expected a list of run lengths"),
        ({"size": [2, 2], "counts": "1~"}, "character 1 is '~'"),
        ({"size": [2, 2], "counts": "1T"}, "ends inside a count"),
        ({"size": [2, 2], "counts": "M"}, "count 0 decodes to a negative run length -3"),
        ({"size": [2, 3], "counts": "13"}, "sum to 4, expected height x width = 2 x 3 = 6"),
    ],
)
def test_malformed_rles_are_refused_with_the_field_named(rle, message):
    with pytest.raises(ValueError, match=message):
        rle_to_mask(rle, "segmentation")


def test_mask_to_rle_refuses_other_than_two_dimensions():
    with pytest.raises(ValueError, match=r"mask: expected shape \(H, W\)"):
        mask_to_rle(np.zeros((2, 2, 1)))
