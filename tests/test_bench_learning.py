"""The learning-curve benchmark: per-class scores and a smoke run through train.py."""

from __future__ import annotations

import json
import math

import pytest
import torch

from benchmarks import bench_learning, harness


def test_class_scores_on_a_hand_computed_case():
    """Class 0: errors 1, 20 deg and a failed fit, all at 1 cm; class 2: 4 deg at 6 cm.
    5deg5cm is 1/3 and 0 (mean 1/6), 10deg10cm 1/3 and 1 (mean 2/3), medians 20 and 4 deg."""
    rotation = torch.deg2rad(torch.tensor([1.0, 20.0, math.inf, 4.0], dtype=torch.float64))
    translation = torch.tensor([0.01, 0.01, math.inf, 0.06], dtype=torch.float64)
    classes = torch.tensor([0, 0, 0, 2])
    scores = bench_learning.class_scores(rotation, translation, classes, {0: "bottle", 2: "camera"})
    assert set(scores) == {"bottle", "camera", "mean"}
    assert scores["bottle"]["count"] == 3 and scores["mean"]["count"] == 4
    assert scores["bottle"]["median_rotation_deg"] == pytest.approx(20.0)
    assert scores["camera"]["median_rotation_deg"] == pytest.approx(4.0)
    assert scores["bottle"]["acc_5deg5cm"] == pytest.approx(1 / 3)
    assert scores["camera"]["acc_5deg5cm"] == 0.0 and scores["camera"]["acc_10deg10cm"] == 1.0
    assert scores["mean"]["acc_5deg5cm"] == pytest.approx(1 / 6)
    assert scores["mean"]["acc_10deg10cm"] == pytest.approx(2 / 3)
    assert scores["mean"]["median_rotation_deg"] == pytest.approx(12.0)


def test_a_smoke_curve_evaluates_at_every_point_and_writes_its_files(
    tiny_datasets, tmp_path, monkeypatch
):
    monkeypatch.setattr(harness, "RESULTS_DIR", tmp_path)
    monkeypatch.setattr(bench_learning, "RESULTS_DIR", tmp_path)
    monkeypatch.setattr(bench_learning, "LEARNING_DIR", tmp_path)
    monkeypatch.setattr(bench_learning, "SCRATCH_DIR", tmp_path / "scratch")
    bench_learning.main(
        [
            "--name",
            "smoke",
            "--minutes",
            "none",
            "--every-steps",
            "2",
            "experiment=nocs",
            "debug=smoke",
            "torch_threads=1",
            "model.inputs=rgbd",
            f"data.sources.synthetic.root={tiny_datasets['nocs']}",
            "~callbacks.progress_bar",
        ]
    )
    report = json.loads((tmp_path / "learning_smoke.json").read_text())
    assert [p["step"] for p in report["curve"]] == [2, 4]
    assert report["commit"] and report["command"].startswith("python")
    for point in report["curve"]:
        assert "mean" in point["scores"] and len(point["scores"]) >= 2
        assert all(0.0 <= s["acc_10deg5cm"] <= 1.0 for s in point["scores"].values())
    assert report["curve"][1]["minutes"] > report["curve"][0]["minutes"]
    assert (tmp_path / "learning_smoke.png").stat().st_size > 0


def test_a_time_budget_stops_the_run_before_its_last_step(tiny_datasets, tmp_path, monkeypatch):
    monkeypatch.setattr(harness, "RESULTS_DIR", tmp_path)
    monkeypatch.setattr(bench_learning, "RESULTS_DIR", tmp_path)
    monkeypatch.setattr(bench_learning, "LEARNING_DIR", tmp_path)
    monkeypatch.setattr(bench_learning, "SCRATCH_DIR", tmp_path / "scratch")
    bench_learning.main(
        [
            "--name",
            "budget",
            "--minutes",
            "0",
            "experiment=nocs",
            "debug=smoke",
            "torch_threads=1",
            "trainer.max_steps=50",
            f"data.sources.synthetic.root={tiny_datasets['nocs']}",
            "~callbacks.progress_bar",
        ]
    )
    report = json.loads((tmp_path / "learning_budget.json").read_text())
    assert report["global_step"] == 1 and [p["step"] for p in report["curve"]] == [1]
    assert report["finished"]
