"""A smoke-trained PointPose checkpoint through eval.py's evaluation, and its evaluation crops."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from training_setup import CONFIG_DIR, REPO_ROOT, compose_train_config

from posenet.evaluation.pipeline import evaluation_crops


def test_evaluation_crops_carry_the_mask_and_points_a_point_model_reads(fake_scenes):
    crop = {"crop_size": 32, "label_stride": 2}
    options = {"classes": "object", "object_ids": [1, 2], "min_visible_fraction": 0.0}
    plain = evaluation_crops(fake_scenes, crop, **options)[0]
    assert "mask" not in plain and "points" not in plain
    item = evaluation_crops(fake_scenes, crop, mask=True, **options)[0]
    assert item["mask"].shape == (16, 16) and item["points"].shape == (3, 16, 16)
    # The mask is the object's: its pixels have depth, and lie at the object's distance.
    depth = item["points"][2][item["mask"]]
    assert item["mask"].any() and torch.all(depth > 0)
    assert torch.all((depth - item["t"][2]).abs() < 0.2)


def _smoke_train_and_evaluate(train_module, tmp_path: Path, overrides: list[str]):
    """Smoke-train with ``overrides`` (test step off), evaluate the checkpoint as eval.py does;
    returns the metrics and the evaluation's output folder."""
    from hydra import compose, initialize_config_dir

    from posenet.evaluation import run

    result = train_module.train(
        compose_train_config([*overrides, "debug=smoke", "test=false"], tmp_path / "train")
    )
    out = tmp_path / "eval"
    fixed = [
        f"ckpt_path={result['checkpoint']}",
        f"paths.root_dir={REPO_ROOT}",
        f"paths.output_dir={out}",
        "progress=false",
        "num_qualitative=0",
        "torch_threads=1",
    ]
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("eval", overrides=fixed)
    return run.evaluate(cfg, verbose=False).metrics, out


@pytest.mark.slow
def test_a_smoke_trained_point_model_evaluates_end_to_end(train_module, tmp_path):
    overrides = [
        "experiment=rotation_points",
        # its own tiny data (rotation_pose's six objects), generated on first use
        f"data.sources.synthetic.root={tmp_path / 'rotation_pose'}",
    ]
    metrics, out = _smoke_train_and_evaluate(train_module, tmp_path, overrides)
    assert metrics["level"] == "instance" and metrics["settings"]["model"] == "direct"
    assert metrics["summary"]["targets"] > 0
    records = json.loads((out / "estimates.json").read_text())
    # Every crop of the tiny test split has enough points: each gets an estimate.
    assert records and all(r["success"] for r in records)
    assert Path(out / "metrics.json").is_file()


@pytest.mark.slow
@pytest.mark.parametrize(
    ("experiment", "level", "kind"),
    [("nocs_points", "category", "nocs"), ("coords_points", "instance", "coords")],
)
def test_a_smoke_trained_point_correspondence_model_evaluates_end_to_end(
    train_module, tmp_path, experiment, level, kind
):
    overrides = [f"experiment={experiment}", f"data.sources.synthetic.root={tmp_path / 'data'}"]
    metrics, out = _smoke_train_and_evaluate(train_module, tmp_path, overrides)
    assert metrics["level"] == level and metrics["settings"]["model"] == kind
    assert metrics["summary"]["targets"] > 0
    records = json.loads((out / "estimates.json").read_text())
    # One record per object of the test split, each claimed by its image: the point model's
    # crops carry the mask and points it reads, whether or not its untrained fit succeeds.
    assert len(records) == metrics["summary"]["targets"]
    # Category level also writes the estimates as NOCS's per-image results pickles, which score
    # as the checkpoint's own evaluation did.
    pickles = out / "nocs_results"
    assert (metrics["settings"].get("nocs_pickles") is not None) == (level == "category")
    if level == "category":
        from posenet.metrics.nocs_pickles import read_nocs_pickles

        predictions, ground_truths = read_nocs_pickles(pickles)
        assert sum(len(g) for g in ground_truths.values()) == metrics["summary"]["targets"]
        assert sum(len(p) for p in predictions.values()) == len(records)
