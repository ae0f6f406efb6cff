import json
import math

import cv2
import numpy as np
import trimesh
from claimed import claimed

from posenet.assets.model import ObjectModel
from posenet.evaluation.report import (
    draw_boxes,
    evaluation_markdown,
    json_ready,
    qualitative_image_indices,
    write_evaluation_report,
)
from posenet.evaluation.scoring import (
    EvaluationImage,
    TargetObject,
    score_categories,
    score_instances,
)
from posenet.geometry.symmetry import Symmetry

K = np.array([[300.0, 0.0, 159.5], [0.0, 300.0, 119.5], [0.0, 0.0, 1.0]])


def test_boxes_are_drawn_through_the_projected_corners():
    pose = np.eye(4)
    pose[:3, 3] = [0.02, -0.01, 0.6]
    size = np.array([0.1, 0.08, 0.06])
    image = draw_boxes(
        np.zeros((240, 320, 3), np.uint8), K, [pose], [size], (255, 0, 0), thickness=1
    )
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
    corners = 0.5 * signs * size
    pixels, _ = cv2.projectPoints(corners, np.zeros(3), pose[:3, 3], K, None)
    for u, v in pixels.reshape(-1, 2):
        patch = image[
            int(round(v)) - 1 : int(round(v)) + 2, int(round(u)) - 1 : int(round(u)) + 2, 0
        ]
        assert patch.max() > 100
    assert image[..., 1:].max() == 0 and image[120, 160, 0] == 0  # box interior stays empty
    behind = pose.copy()
    behind[2, 3] = -0.6
    assert (
        draw_boxes(np.zeros((240, 320, 3), np.uint8), K, [behind], [size], (255, 0, 0)).max() == 0
    )


def test_json_ready_turns_numpy_and_non_finite_values_into_json():
    payload = json_ready(
        {"a": np.float32(0.5), "b": np.array([1.0, np.nan]), "c": (np.int64(3), math.inf)}
    )
    assert payload == {"a": 0.5, "b": [1.0, None], "c": [3, None]}
    json.dumps(payload, allow_nan=False)


def test_qualitative_images_are_spread_evenly():
    assert qualitative_image_indices(3, 10) == [0, 4, 9]
    assert qualitative_image_indices(5, 2) == [0, 1]
    assert qualitative_image_indices(0, 10) == []


def _images_and_estimates():
    model = ObjectModel("box", 1, trimesh.creation.box((0.1, 0.06, 0.04)), category="laptop")
    target = TargetObject(
        1,
        1,
        5,
        np.eye(3),
        np.array([0.0, 0.0, 0.6]),
        np.zeros(3),
        np.array([0.1, 0.06, 0.04]),
        Symmetry.none(),
        None,
        1.0,
    )
    image = EvaluationImage(0, "000000", 0, 0, K, (240, 320), (target,))
    estimate = claimed(
        "000000",
        1,
        1.0,
        np.eye(3),
        np.array([0.001, 0.0, 0.6]),
        np.array([0.1, 0.06, 0.04]),
        scale=1.0,
    )
    return model, image, estimate


def test_instance_report_writes_every_file_and_a_table_of_its_numbers(tmp_path):
    model, image, estimate = _images_and_estimates()
    evaluation = score_instances([image], [estimate], {1: model})
    payload = {
        "level": "instance",
        "source": "unit test",
        "settings": {"refine": "icp"},
        "summary": evaluation.summary(),
        "per_object": evaluation.per_object(),
        "timing": {"images": 1, "device": "cpu", "ms_per_image": {"total": 12.5}},
    }
    files, table = write_evaluation_report(
        tmp_path, payload, evaluation, {"000000": np.zeros((240, 320, 3), np.uint8)}
    )
    assert {
        "metrics.json",
        "metrics.md",
        "error_cdfs.png",
        "ap_vs_threshold.png",
        "precision_recall.png",
        "qualitative/000000.png",
    } == set(files)
    for path in files.values():
        assert path.is_file() and path.stat().st_size > 0
    assert not list(tmp_path.glob(".*.tmp"))  # atomic writes leave no temporaries
    written = json.loads((tmp_path / "metrics.json").read_text())
    assert written["summary"]["add_s_0.1d"] == 1.0 and "metrics.md" in written["files"]
    assert (
        "| ADD(-S)@0.1d % | 100.0 |" in table
        and "| total | 12.5 |" in table
        and "- refine: icp" in table
    )
    assert cv2.imread(str(files["error_cdfs.png"])) is not None


def test_instance_table_shows_bops_ar_only_with_vsd():
    model, image, estimate = _images_and_estimates()
    summary = score_instances([image], [estimate], {1: model}).summary()
    payload = {"level": "instance", "source": "unit test", "summary": summary, "per_object": {}}
    assert "AR_VSD" not in evaluation_markdown(payload)
    payload["summary"] = dict(summary, ar_vsd=0.5, ar=(0.5 + 1.0 + 1.0) / 3)
    table = evaluation_markdown(payload)
    assert "| AR_VSD % | 50.0 |" in table and "| AR (VSD, MSSD, MSPD; BOP) % | 83.3 |" in table
    assert "| AR (MSSD, MSPD; no VSD) % | 100.0 |" in table


def test_category_report_prints_both_modes(tmp_path):
    _, image, estimate = _images_and_estimates()
    estimate = claimed(
        "000000", 5, 1.0, np.eye(3), np.array([0.0, 0.0, 0.6]), np.array([0.1, 0.06, 0.04])
    )
    evaluation = score_categories([image], [estimate])
    payload = {
        "level": "category",
        "source": "unit test",
        "summary": evaluation.summary(),
        "per_class": evaluation.exact.per_class(),
        "num_ground_truths": evaluation.exact.num_ground_truths,
    }
    table = evaluation_markdown(payload)
    assert (
        "| 5deg5cm | 100.0 | 100.0 |" in table
        and "| laptop | 1 |" in table
        and "| bottle | 0 | n/a" in table
    )
    files, _ = write_evaluation_report(tmp_path, payload, evaluation)
    assert "ap_vs_threshold.png" in files
