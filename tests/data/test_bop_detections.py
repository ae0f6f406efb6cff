"""BOP detections files: reading, writing, errors naming the record; crops around detections."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from posenet.data.bop_detections import Detection, read_bop_detections, write_bop_detections
from posenet.data.coco_rle import mask_to_rle
from posenet.data.crop_dataset import ObjectCropDataset


def _record(**changes):
    record = {
        "scene_id": 48,
        "image_id": 1,
        "category_id": 5,
        "bbox": [10.5, 20.0, 30.0, 40.25],
        "score": 0.9,
        "time": 0.25,
    }
    return {**record, **changes}


def _write(path, records):
    path.write_text(json.dumps(records))
    return path


def test_a_detections_file_reads_as_bop_writes_it(tmp_path):
    mask = np.zeros((6, 8), bool)
    mask[1:4, 2:5] = True
    records = [
        _record(),
        _record(image_id=2, segmentation=mask_to_rle(mask)),
        _record(image_id=2, category_id=6, segmentation=mask_to_rle(mask, compressed=True)),
    ]
    first, second, third = read_bop_detections(_write(tmp_path / "dets.json", records))
    assert (first.index, first.image_key, first.category_id) == (0, (48, 1), 5)
    assert first.bbox == (10.5, 20.0, 30.0, 40.25) and first.score == 0.9 and first.time == 0.25
    assert first.mask() is None and first.mask_size is None
    assert second.mask_size == (6, 8) and third.index == 2
    np.testing.assert_array_equal(second.mask(), mask)
    np.testing.assert_array_equal(third.mask(), mask)


def test_writing_encodes_masks_and_reads_back(tmp_path):
    mask = np.eye(5, dtype=bool)
    path = write_bop_detections(
        tmp_path / "out.json",
        [_record(segmentation=mask), Detection(7, 1, 0, 2, (1.0, 2.0, 3.0, 4.0), 0.5)],
        compressed=True,
    )
    stored = json.loads(path.read_text())
    assert isinstance(stored[0]["segmentation"]["counts"], str)
    assert stored[1] == {
        "scene_id": 1,
        "image_id": 0,
        "category_id": 2,
        "bbox": [1.0, 2.0, 3.0, 4.0],
        "score": 0.5,
        "time": -1.0,
    }
    first, second = read_bop_detections(path)
    np.testing.assert_array_equal(first.mask(), mask)
    assert second.image_key == (1, 0) and second.time == -1.0


def test_time_is_optional(tmp_path):
    record = _record()
    del record["time"]
    (detection,) = read_bop_detections(_write(tmp_path / "d.json", [record]))
    assert detection.time == -1.0


@pytest.mark.parametrize(
    "record, message",
    [
        ([1, 2], "record 1: expected a JSON object, got list"),
        ({"scene_id": 1}, r"record 1: missing \['image_id', 'category_id', 'bbox', 'score'\]"),
        (_record(scene_id=-1), "record 1: scene_id: expected an integer >= 0, got -1"),
        (_record(image_id=True), "record 1: image_id: expected an integer >= 0, got True"),
        (_record(category_id=2.0), "record 1: category_id: expected an integer"),
        (_record(bbox=[1, 2, 3]), r"record 1: bbox: expected \[x, y, width, height\]"),
        (_record(bbox=[1, 2, 0, 3]), "record 1: bbox: expected a positive width and height"),
        (_record(bbox=[1, "a", 2, 3]), "record 1: bbox: expected a finite number, got 'a'"),
        (_record(score=None), "record 1: score: expected a finite number, got None"),
        (_record(time="fast"), "record 1: time: expected a finite number"),
        (
            _record(segmentation={"size": [2, 2], "counts": [1, 1]}),
            "record 1: segmentation.counts: the run lengths sum to 2",
        ),
        (_record(segmentation={"counts": "12"}), r"record 1: segmentation: missing \['size'\]"),
    ],
)
def test_malformed_records_are_refused_naming_the_file_and_record(tmp_path, record, message):
    path = _write(tmp_path / "bad.json", [_record(), record])
    with pytest.raises(ValueError, match=f"detections: .*bad.json {message}"):
        read_bop_detections(path)


def test_bad_files_are_refused_naming_the_path(tmp_path):
    with pytest.raises(ValueError, match="detections: no detections file at .*missing.json"):
        read_bop_detections(tmp_path / "missing.json")
    (tmp_path / "broken.json").write_text("[{")
    with pytest.raises(ValueError, match="detections: .*broken.json is not valid JSON"):
        read_bop_detections(tmp_path / "broken.json")
    _write(tmp_path / "dict.json", {"detections": []})
    with pytest.raises(ValueError, match="dict.json: expected a JSON list .* got a dict"):
        read_bop_detections(tmp_path / "dict.json")
    with pytest.raises(ValueError, match="detections: record 0: bbox"):
        write_bop_detections(tmp_path / "w.json", [_record(bbox=[0, 0, -1, 1])])
    assert not (tmp_path / "w.json").exists()


# ------------------------------------------------------------------ crops around detections
KEYS = ("rgb", "points", "mask", "box_center", "box_size", "K", "K_crop", "class_index")
MODEL_KEYS = ("center", "extents", "diagonal", "obj_id", "symmetry_axis", "model_points")


def _crops(scenes, **options):
    defaults = {"crop_size": 32, "label_stride": 2, "scale_jitter": 0.0, "shift_jitter": 0.0}
    defaults.update(cache=False, model_points=8, min_visible_fraction=0.0)
    return ObjectCropDataset(scenes, **defaults | options)


def _ground_truth_detections(item, category=False):
    """One detection per object: its visible box and mask, as a perfect detector gives them."""
    from posenet.assets.categories import category_id

    return [
        Detection(
            index=k,
            scene_id=int(item["scene_id"]),
            image_id=0,
            category_id=category_id(obj["category"]) if category else obj["obj_id"],
            bbox=tuple(float(v) for v in obj["bbox_visib"]),
            score=1.0,
            segmentation=mask_to_rle(np.asarray(item["mask"]) == obj["instance_id"]),
        )
        for k, obj in enumerate(item["objects"])
    ]


@pytest.mark.parametrize("labels", [False, True])
def test_detections_of_the_ground_truth_give_the_ground_truth_crops(fake_scenes, labels):
    crops = _crops(fake_scenes, classes="object", labels=labels, points=True)
    item = fake_scenes[1]
    expected = crops.scene_crops(item, 1)
    got = crops.detection_crops(item, 1, _ground_truth_detections(item))
    assert len(got) == len(expected) == 2
    for k, (a, b) in enumerate(zip(got, expected)):
        for key in KEYS + MODEL_KEYS:
            if key == "mask" and not labels:
                assert key not in a
                continue
            torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, msg=key)
        # No ground truth: no pose, no instance, no coordinates; the record's index instead.
        assert torch.isnan(a["R"]).all() and torch.isnan(a["t"]).all()
        assert int(a["instance_id"]) == -1 and int(a["detection_index"]) == k
        assert "coords" not in a


def test_category_detections_take_the_nocs_class_and_know_no_instance_box(fake_scenes):
    crops = _crops(fake_scenes, classes="category", labels=False)
    item = fake_scenes[0]
    expected = crops.scene_crops(item, 0)
    got = crops.detection_crops(item, 0, _ground_truth_detections(item, True), "category")
    for a, b in zip(got, expected):
        torch.testing.assert_close(a["rgb"], b["rgb"], rtol=0, atol=0)
        assert int(a["class_index"]) == int(b["class_index"])
        assert torch.isnan(a["extents"]).all() and torch.isnan(a["diagonal"])
        assert torch.isnan(a["model_points"]).all() and int(a["obj_id"]) == 0


def test_detection_crops_refuse_what_they_cannot_crop(fake_scenes):
    item = fake_scenes[0]
    detection = _ground_truth_detections(item)[0]
    masked = _crops(fake_scenes, classes="object", labels=True)
    bare = Detection(3, 0, 0, 1, detection.bbox, 0.5)
    with pytest.raises(ValueError, match="detection 3: has no segmentation"):
        masked.detection_crops(item, 0, [bare])
    small = Detection(4, 0, 0, 1, detection.bbox, 0.5, segmentation=mask_to_rle(np.ones((4, 4))))
    with pytest.raises(ValueError, match=r"detection 4: segmentation size \[4, 4\] differs"):
        masked.detection_crops(item, 0, [small])
    plain = _crops(fake_scenes, classes="object", labels=False)
    with pytest.raises(ValueError, match="detection 5: category_id 9 names no model"):
        plain.detection_crops(item, 0, [Detection(5, 0, 0, 9, detection.bbox, 0.5)])
    with pytest.raises(ValueError, match="detections of NOCS categories need classes='category'"):
        plain.detection_crops(item, 0, [detection], "category")
    with pytest.raises(ValueError, match="ids: unknown kind 'mask'"):
        plain.detection_crops(item, 0, [detection], "mask")
    category = _crops(fake_scenes, classes="category", labels=False)
    with pytest.raises(ValueError, match="category_id 7 is no NOCS category id"):
        category.detection_crops(item, 0, [Detection(6, 0, 0, 7, detection.bbox, 0.5)], "category")


def test_the_visible_box_is_the_segmentations_box_not_the_amodal_bbox():
    mask = np.zeros((6, 8), dtype=bool)
    mask[2:4, 3:7] = True  # rows 2-3, columns 3-6
    amodal = (1.0, 1.0, 7.0, 5.0)  # BOP's bbox: the whole object, occluded parts included
    detection = Detection(0, 1, 0, 2, amodal, 0.9, segmentation=mask_to_rle(mask, True))
    assert detection.visible_box() == (3.0, 2.0, 4.0, 2.0)
    assert detection.visible_box(mask) == (3.0, 2.0, 4.0, 2.0)
    assert Detection(1, 1, 0, 2, amodal, 0.9).visible_box() == amodal
    empty = Detection(2, 1, 0, 2, amodal, 0.9, segmentation=mask_to_rle(mask & False))
    assert empty.visible_box() == amodal
