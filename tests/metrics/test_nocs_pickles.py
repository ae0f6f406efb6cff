"""The published per-image NOCS results pickles: restricted loading, reading, writing."""

from __future__ import annotations

import collections
import math
import os
import pickle
import pickletools

import numpy as np
import pytest

from posenet.metrics.nocs_map import NocsGroundTruth, NocsPrediction
from posenet.metrics.nocs_pickles import (
    load_nocs_pickle,
    nocs_pickle_record,
    read_nocs_pickles,
    write_nocs_pickle,
)


def _turn_y(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _image():
    truths = [
        NocsGroundTruth(6, np.eye(3), [0.1, 0.0, 0.5], [0.1, 0.2, 0.3], handle_visible=False),
        NocsGroundTruth(5, _turn_y(0.3), [-0.2, 0.1, 0.8], [0.3, 0.02, 0.25]),
    ]
    predictions = [
        NocsPrediction(6, 0.9, _turn_y(0.1), [0.11, 0.0, 0.5], [0.1, 0.2, 0.28]),
        NocsPrediction.failure(5, 0.4),
    ]
    return predictions, truths


def test_a_written_record_holds_the_published_fields_by_hand(tmp_path):
    predictions, truths = _image()
    path = write_nocs_pickle(
        tmp_path / "results_real_test_scene_1_0000.pkl",
        nocs_pickle_record("data/real/test/scene_1/0000", predictions, truths, image_id=7),
    )
    with open(path, "rb") as handle:
        raw = pickle.load(handle)  # our own file, so the plain loader is safe here
    diagonal = math.sqrt(0.1**2 + 0.2**2 + 0.3**2)
    expected_RT = np.eye(4)
    expected_RT[:3, :3] *= diagonal
    expected_RT[:3, 3] = [0.1, 0.0, 0.5]
    np.testing.assert_allclose(raw["gt_RTs"][0], expected_RT, atol=1e-15)
    np.testing.assert_allclose(raw["gt_scales"][0], np.array([0.1, 0.2, 0.3]) / diagonal)
    np.testing.assert_array_equal(raw["gt_class_ids"], [6, 5])
    np.testing.assert_array_equal(raw["gt_handle_visibility"], [0, 1])
    np.testing.assert_array_equal(raw["pred_class_ids"], [6, 5])
    np.testing.assert_array_equal(raw["pred_scores"], [0.9, 0.4])
    assert raw["pred_bboxes"].shape == (2, 4)
    assert np.all(np.isnan(raw["pred_RTs"][1])) and np.all(np.isnan(raw["pred_scales"][1]))
    assert isinstance(raw["image_id"], np.int64) and raw["image_id"] == 7


def test_a_pickle_of_plain_numpy_arrays_round_trips(tmp_path):
    predictions, truths = _image()
    folder = tmp_path / "results"
    folder.mkdir()
    write_nocs_pickle(folder / "a.pkl", nocs_pickle_record("scene_1/0000", predictions, truths))
    write_nocs_pickle(folder / "b.pkl", nocs_pickle_record("scene_1/0001", [], truths[:1]))
    read_predictions, read_truths = read_nocs_pickles(folder)
    assert list(read_truths) == ["scene_1/0000", "scene_1/0001"]
    assert read_predictions["scene_1/0001"] == []
    for read, original in zip(read_truths["scene_1/0000"], truths):
        assert read.class_id == original.class_id
        assert read.handle_visible == original.handle_visible
        np.testing.assert_allclose(read.R, original.R, atol=1e-12)
        np.testing.assert_allclose(read.t, original.t, atol=1e-12)
        np.testing.assert_allclose(read.size, original.size, atol=1e-12)
    first, failed = read_predictions["scene_1/0000"]
    assert (first.class_id, first.score, first.success) == (6, 0.9, True)
    np.testing.assert_allclose(first.R, _turn_y(0.1), atol=1e-12)
    np.testing.assert_allclose(first.size, [0.1, 0.2, 0.28], atol=1e-12)
    assert (failed.class_id, failed.score, failed.success) == (5, 0.4, False)


def test_a_list_of_images_in_one_file_takes_ids_from_image_id_or_the_file(tmp_path):
    predictions, truths = _image()
    with_id = nocs_pickle_record("x", predictions, truths, image_id=3)
    del with_id["image_path"]
    without = nocs_pickle_record("y", [], truths)
    del without["image_path"]
    write_nocs_pickle(tmp_path / "pred_result.pkl", [with_id, without])
    _, read_truths = read_nocs_pickles(tmp_path / "pred_result.pkl")
    assert list(read_truths) == ["3", "pred_result#1"]


class _Ordered(collections.OrderedDict):
    pass


class _RunsACommand:
    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def test_other_classes_are_refused_by_name_without_running(tmp_path):
    subclass = tmp_path / "subclass.pkl"
    subclass.write_bytes(pickle.dumps(_Ordered(gt_class_ids=np.zeros(0)), protocol=4))
    with pytest.raises(ValueError, match=r"subclass\.pkl refers to .*test_nocs_pickles\._Ordered"):
        load_nocs_pickle(subclass)
    ordered = tmp_path / "ordered.pkl"
    ordered.write_bytes(pickle.dumps(collections.OrderedDict(a=1), protocol=4))
    with pytest.raises(ValueError, match=r"ordered\.pkl refers to collections\.OrderedDict"):
        read_nocs_pickles(ordered)
    marker = tmp_path / "ran"
    command = tmp_path / "command.pkl"
    command.write_bytes(pickle.dumps({"gt_RTs": _RunsACommand(str(marker))}, protocol=2))
    with pytest.raises(ValueError, match=r"command\.pkl refers to (posix|nt|os)\.system"):
        read_nocs_pickles(command)
    assert not marker.exists()


def test_corrupt_pickles_and_malformed_fields_name_the_file_and_field(tmp_path):
    broken = tmp_path / "broken.pkl"
    broken.write_bytes(b"\x80\x04not a pickle")
    with pytest.raises(ValueError, match=r"broken\.pkl is not a readable pickle"):
        read_nocs_pickles(broken)
    predictions, truths = _image()
    record = nocs_pickle_record("im", predictions, truths)
    record["gt_scales"] = record["gt_scales"][:, :2]
    write_nocs_pickle(tmp_path / "shape.pkl", record)
    with pytest.raises(ValueError, match=r"shape\.pkl: image 'im'\.gt_scales: expected shape"):
        read_nocs_pickles(tmp_path / "shape.pkl")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValueError, match=r"no \.pkl results files in .*empty"):
        read_nocs_pickles(empty)


def _rename_numpy_core(data: bytes) -> bytes:
    # NumPy 2 writes numpy._core.*; NumPy 1 wrote numpy.core.*. Protocol 4 stores module names as
    # SHORT_BINUNICODE (opcode 0x8c, one length byte), so the length byte changes too, and its
    # FRAME lengths: pickletools.optimize writes the frames anew.
    new = b"numpy._core.multiarray"
    old = b"numpy.core.multiarray"
    renamed = data.replace(b"\x8c" + bytes([len(new)]) + new, b"\x8c" + bytes([len(old)]) + old)
    return pickletools.optimize(renamed.replace(new, old))  # protocol 2: GLOBAL is text


@pytest.mark.parametrize("protocol", [2, 4])
def test_a_pickle_written_under_numpy_1_names_loads(tmp_path, protocol):
    predictions, truths = _image()
    record = nocs_pickle_record("im", predictions, truths, image_id=12)
    data = _rename_numpy_core(pickle.dumps(record, protocol=protocol))
    names = {
        str(arg)
        for op, arg, _ in pickletools.genops(data)
        if op.name in ("GLOBAL", "SHORT_BINUNICODE")
    }
    assert any("numpy.core.multiarray" in name for name in names)
    assert not any("numpy._core" in name for name in names)
    (tmp_path / "numpy1.pkl").write_bytes(data)
    loaded = load_nocs_pickle(tmp_path / "numpy1.pkl")
    assert isinstance(loaded["image_id"], np.integer) and loaded["image_id"] == 12
    np.testing.assert_array_equal(loaded["gt_RTs"], record["gt_RTs"])
    np.testing.assert_array_equal(loaded["pred_class_ids"], [6, 5])
    assert loaded["pred_class_ids"].dtype == np.int32
    _, read_truths = read_nocs_pickles(tmp_path / "numpy1.pkl")
    assert list(read_truths) == ["im"]


class _Allocates:
    """Pickles as a call that asks for memory without carrying the data."""

    def __init__(self, call):
        self.call = call

    def __reduce__(self):
        return self.call


@pytest.mark.parametrize(
    "call, message",
    [
        # NumPy's own array constructor, with a shape the file's few bytes cannot fill.
        (
            (np.zeros(1).__reduce__()[0], (np.ndarray, (10**10,), b"b")),
            "an array of 10000000000 elements",
        ),
        ((np.ndarray, ((10**10,),)), "numpy.ndarray called directly"),
    ],
    ids=["reconstruct", "ndarray"],
)
def test_a_small_pickle_asking_for_a_huge_array_is_refused_before_allocating(
    tmp_path, call, message
):
    path = tmp_path / "bomb.pkl"
    path.write_bytes(pickle.dumps(_Allocates(call), protocol=2))
    assert path.stat().st_size < 300
    # A ValueError naming the file (NocsResultsError), before any memory is taken.
    with pytest.raises(ValueError, match=message) as info:
        load_nocs_pickle(path)
    assert str(path) in str(info.value)
