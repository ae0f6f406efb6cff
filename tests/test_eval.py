"""eval.py end to end: predictions mode on rendered datasets, a smoke-trained checkpoint, errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from training_setup import CONFIG_DIR, REPO_ROOT, compose_train_config

from posenet.metrics.bop import BopResult, read_bop_results, write_bop_results
from posenet.metrics.nocs_map import NocsPrediction, write_nocs_results

EXPECTED_FILES = {
    "metrics.json",
    "metrics.md",
    "error_cdfs.png",
    "ap_vs_threshold.png",
    "precision_recall.png",
}


@pytest.fixture(scope="module")
def eval_module():
    """The evaluation as eval.py runs it."""
    from posenet.evaluation import run

    return run


@pytest.fixture(scope="module")
def datasets(tiny_datasets):
    """The session's tiny rendered datasets (64x48, 8 scenes; test splits of about 2 scenes)."""
    return tiny_datasets


def _images(root: Path):
    from posenet.data import SceneDataset
    from posenet.evaluation.scoring import evaluation_image

    scenes = SceneDataset(root, split="test")
    return [evaluation_image(scenes[i], i) for i in range(len(scenes))]


def _evaluate(eval_module, out: Path, overrides: list[str]):
    from hydra import compose, initialize_config_dir

    fixed = [
        f"paths.root_dir={REPO_ROOT}",
        f"paths.output_dir={out}",
        "progress=false",
        "num_qualitative=1",
    ]
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("eval", overrides=[*overrides, *fixed])
    return eval_module.evaluate(cfg, verbose=False)


def _ground_truth_csv(path: Path, images, drop: int = 0) -> Path:
    rows = [
        BopResult(im.scene_id, im.im_id, t.obj_id, 1.0, t.R, t.t)
        for im in images
        for t in im.targets
    ]
    return write_bop_results(path, rows[drop:])


def test_ground_truth_as_bop_predictions_scores_one_on_every_recall(
    eval_module, datasets, tmp_path
):
    images = _images(datasets["instance"])
    path = _ground_truth_csv(tmp_path / "gt.csv", images)
    result = _evaluate(
        eval_module, tmp_path / "out", [f"predictions={path}", f"data.root={datasets['instance']}"]
    )
    summary = result.metrics["summary"]
    assert summary["targets"] == sum(len(im.targets) for im in images) > 0
    for name in (
        "add_s_0.1d",
        "add_s_auc",
        "5deg5cm",
        "10deg10cm",
        "ar_mssd",
        "ar_mspd",
        "ar_mssd_mspd",
    ):
        assert summary[name] == pytest.approx(1.0, abs=1e-12), name
    assert all(v["add_s_0.1d"] == 1.0 for v in result.metrics["per_object"].values())
    assert EXPECTED_FILES <= {p.name for p in (tmp_path / "out").iterdir()}
    assert "ADD(-S)@0.1d % | 100.0" in result.table


def test_a_missing_estimate_lowers_recall(eval_module, datasets, tmp_path):
    images = _images(datasets["instance"])
    total = sum(len(im.targets) for im in images)
    path = _ground_truth_csv(
        tmp_path / "gt.csv", images, drop=1
    )  # a failed fit is left out of BOP files
    summary = _evaluate(
        eval_module, tmp_path / "out", [f"predictions={path}", f"data.root={datasets['instance']}"]
    ).metrics["summary"]
    assert summary["estimated"] == total - 1
    assert summary["add_s_0.1d"] == pytest.approx((total - 1) / total)
    assert summary["ar_mssd"] == pytest.approx((total - 1) / total)


def test_bop_options_reach_the_scoring_and_vsd_renders_the_targets(eval_module, datasets, tmp_path):
    # Ground truth less one target: the renderer reproduces the dataset's depth, so every
    # estimated target has VSD 0 and the missing one 1 on every recall, VSD's included.
    images = _images(datasets["instance"])
    total = sum(len(im.targets) for im in images)
    path = _ground_truth_csv(tmp_path / "gt.csv", images, drop=1)
    options = ["bop.vsd=true", "bop.points=sampled", "bop.max_sym_disc_step=0.05"]
    result = _evaluate(
        eval_module,
        tmp_path / "out",
        [f"predictions={path}", f"data.root={datasets['instance']}", *options],
    )
    metrics = result.metrics
    for key, value in {"bop_points": "sampled", "max_sym_disc_step": 0.05, "vsd": True}.items():
        assert metrics["settings"][key] == value, key
    for name in ("ar_vsd", "ar_mssd", "ar_mspd", "ar"):
        assert metrics["summary"][name] == pytest.approx((total - 1) / total), name
    assert "AR (VSD, MSSD, MSPD; BOP) %" in result.table


def test_ground_truth_as_nocs_predictions_scores_one_on_every_ap_in_both_modes(
    eval_module, datasets, tmp_path
):
    images = _images(datasets["nocs"])
    predictions = {
        im.image_id: [
            NocsPrediction(t.class_id, 1.0, t.R, t.box_center, t.extents) for t in im.targets
        ]
        for im in images
    }
    path = write_nocs_results(tmp_path / "gt.json", predictions=predictions)
    result = _evaluate(
        eval_module, tmp_path / "out", [f"predictions={path}", f"data.root={datasets['nocs']}"]
    )
    summary = result.metrics["summary"]
    for mode in ("exact", "legacy"):
        assert set(summary[mode]) == {
            "3D25",
            "3D50",
            "3D75",
            "5deg2cm",
            "5deg5cm",
            "10deg2cm",
            "10deg5cm",
            "10deg10cm",
        }
        assert all(value == pytest.approx(1.0) for value in summary[mode].values()), (
            mode,
            summary[mode],
        )
    assert EXPECTED_FILES <= {p.name for p in (tmp_path / "out").iterdir()}


def test_misses_and_failed_fits_lower_exact_nocs_ap_but_not_legacy_pose_ap(
    eval_module, datasets, tmp_path
):
    # REFERENCES defect 2 on the eval path: legacy pose AP ignores missed objects.
    images = _images(datasets["nocs"])
    predictions = {}
    for im in images:
        kept = [
            NocsPrediction(t.class_id, 1.0, t.R, t.box_center, t.extents) for t in im.targets[::2]
        ]
        failed = [NocsPrediction.failure(t.class_id, 0.5) for t in im.targets[1::2]]
        predictions[im.image_id] = kept + failed
    path = write_nocs_results(tmp_path / "half.json", predictions=predictions)
    summary = _evaluate(
        eval_module, tmp_path / "out", [f"predictions={path}", f"data.root={datasets['nocs']}"]
    ).metrics["summary"]
    assert summary["exact"]["5deg5cm"] < 0.9
    # Legacy pose AP is 1 for every class with a matched object and 0, kept in the mean, for a
    # class whose objects all failed (as the authors' compute_degree_cm_mAP).
    with_ground_truth = {t.class_id for im in images for t in im.targets}
    matched = {t.class_id for im in images for t in im.targets[::2]}
    assert summary["legacy"]["5deg5cm"] == pytest.approx(len(matched) / len(with_ground_truth))


def _pickle_folder(folder: Path, images, predictions) -> Path:
    from posenet.metrics.nocs_pickles import nocs_pickle_record, write_nocs_pickle

    folder.mkdir()
    for number, im in enumerate(images):
        truths = [t.nocs_ground_truth() for t in im.targets]
        record = nocs_pickle_record(im.image_id, predictions.get(im.image_id, []), truths)
        write_nocs_pickle(folder / f"results_test_{number:04d}.pkl", record)
    return folder


def test_results_pickles_score_as_the_nocs_json_path_without_a_dataset(
    eval_module, datasets, tmp_path
):
    images = _images(datasets["nocs"])
    perfect = {
        im.image_id: [
            NocsPrediction(t.class_id, 1.0, t.R, t.box_center, t.extents) for t in im.targets
        ]
        for im in images
    }
    dropped = {image_id: list(entries) for image_id, entries in perfect.items()}
    first = next(image_id for image_id, entries in dropped.items() if entries)
    dropped[first] = dropped[first][1:]
    summaries = {}
    for name, predictions in (("perfect", perfect), ("dropped", dropped)):
        folder = _pickle_folder(tmp_path / f"{name}_pkl", images, predictions)
        pickled = _evaluate(eval_module, tmp_path / f"{name}_out_pkl", [f"predictions={folder}"])
        json_path = write_nocs_results(tmp_path / f"{name}.json", predictions=predictions)
        reference = _evaluate(
            eval_module,
            tmp_path / f"{name}_out_json",
            [f"predictions={json_path}", f"data.root={datasets['nocs']}"],
        ).metrics
        metrics = pickled.metrics
        assert metrics["level"] == "category"
        for mode in ("exact", "legacy"):
            assert metrics["summary"][mode] == pytest.approx(reference["summary"][mode], abs=1e-9)
        assert set(metrics["per_class"]) == set(reference["per_class"])
        for name_of_class, values in reference["per_class"].items():
            assert metrics["per_class"][name_of_class] == pytest.approx(values, abs=1e-9)
        summaries[name] = json.loads((tmp_path / f"{name}_out_pkl" / "metrics.json").read_text())[
            "summary"
        ]
    for mode in ("exact", "legacy"):
        assert all(v == pytest.approx(1.0) for v in summaries["perfect"][mode].values())
    # One object missed of its class: recall, hence every exact AP of that class, drops below 1.
    assert all(v < 1.0 for v in summaries["dropped"]["exact"].values())


def test_checkpoint_estimates_written_as_results_pickles_score_as_their_json(
    eval_module, datasets, tmp_path
):
    from posenet.data import SceneDataset
    from posenet.evaluation.results_files import read_results, write_nocs_pickles

    images = _images(datasets["nocs"])
    predictions = {
        im.image_id: [
            NocsPrediction(t.class_id, 0.9, t.R, t.box_center + 0.01 * k, t.extents)
            for k, t in enumerate(im.targets)
        ][1:]
        for im in images
    }
    json_path = write_nocs_results(tmp_path / "estimates.json", predictions=predictions)
    models = SceneDataset(datasets["nocs"]).models
    _, estimates = read_results(json_path, images, models, "test")
    folder = write_nocs_pickles(tmp_path / "nocs_results", images, estimates, "test")
    assert sorted(p.name for p in folder.iterdir()) == [
        f"results_test_{im.index:04d}.pkl" for im in images
    ]
    pickled = _evaluate(eval_module, tmp_path / "out_pkl", [f"predictions={folder}"]).metrics
    reference = _evaluate(
        eval_module,
        tmp_path / "out_json",
        [f"predictions={json_path}", f"data.root={datasets['nocs']}"],
    ).metrics
    for mode in ("exact", "legacy"):
        assert pickled["summary"][mode] == pytest.approx(reference["summary"][mode], abs=1e-9)
    assert 0.0 < reference["summary"]["exact"]["10deg5cm"] < 1.0  # misses and offsets count


def test_a_single_results_pickle_scores_one_in_both_modes_for_ground_truth_predictions(
    eval_module, tmp_path
):
    from posenet.metrics.nocs_map import NocsGroundTruth
    from posenet.metrics.nocs_pickles import nocs_pickle_record, write_nocs_pickle

    truths = [
        NocsGroundTruth(1, np.eye(3), [0.0, 0.0, 0.6], [0.06, 0.2, 0.06]),
        NocsGroundTruth(6, np.eye(3), [0.2, 0.0, 0.7], [0.12, 0.1, 0.09], handle_visible=True),
    ]
    predictions = [NocsPrediction(g.class_id, 0.9, g.R, g.t, g.size) for g in truths]
    path = write_nocs_pickle(
        tmp_path / "results_one.pkl", nocs_pickle_record("scene_1/0000", predictions, truths)
    )
    summary = _evaluate(eval_module, tmp_path / "out", [f"predictions={path}"]).metrics["summary"]
    for mode in ("exact", "legacy"):
        assert len(summary[mode]) == 8
        assert all(value == pytest.approx(1.0) for value in summary[mode].values()), summary


def test_an_unsafe_results_pickle_is_refused_by_eval(eval_module, tmp_path):
    import collections
    import pickle

    path = tmp_path / "results_bad.pkl"
    path.write_bytes(pickle.dumps(collections.OrderedDict(gt_class_ids=[1]), protocol=4))
    with pytest.raises(ValueError, match=r"results_bad\.pkl refers to collections\.OrderedDict"):
        _evaluate(eval_module, tmp_path / "out", [f"predictions={path}"])


@pytest.mark.parametrize(
    "edit, message",
    [
        (
            lambda rows: rows + [BopResult(999, 0, rows[0].obj_id, 1.0, np.eye(3), np.ones(3))],
            "scene_id 999, im_id 0",
        ),
        (lambda rows: rows + [BopResult(0, 0, 99999, 1.0, np.eye(3), np.ones(3))], "obj_id 99999"),
    ],
)
def test_predictions_naming_what_the_dataset_lacks_are_refused(
    eval_module, datasets, tmp_path, edit, message
):
    images = _images(datasets["instance"])
    rows = read_bop_results(_ground_truth_csv(tmp_path / "gt.csv", images))
    path = write_bop_results(tmp_path / "bad.csv", edit(rows))
    with pytest.raises(ValueError, match=f"predictions: .*bad.csv.*{message}"):
        _evaluate(
            eval_module,
            tmp_path / "out",
            [f"predictions={path}", f"data.root={datasets['instance']}"],
        )


def test_nocs_predictions_for_unknown_images_are_refused(eval_module, datasets, tmp_path):
    path = write_nocs_results(
        tmp_path / "bad.json", predictions={"424242": [NocsPrediction.failure(1, 0.1)]}
    )
    with pytest.raises(ValueError, match="predictions: .*bad.json.*'424242'"):
        _evaluate(
            eval_module, tmp_path / "out", [f"predictions={path}", f"data.root={datasets['nocs']}"]
        )


def test_missing_files_and_arguments_give_clear_errors(eval_module, datasets, tmp_path):
    with pytest.raises(ValueError, match="ckpt_path: no checkpoint at .*nothing.ckpt"):
        _evaluate(eval_module, tmp_path / "a", [f"ckpt_path={tmp_path / 'nothing.ckpt'}"])
    with pytest.raises(ValueError, match="predictions: no predictions file at .*nothing.csv"):
        _evaluate(
            eval_module,
            tmp_path / "b",
            [f"predictions={tmp_path / 'nothing.csv'}", f"data.root={datasets['instance']}"],
        )
    with pytest.raises(ValueError, match="expected exactly one of them"):
        _evaluate(eval_module, tmp_path / "c", [])
    empty = tmp_path / "empty.csv"
    write_bop_results(empty, [])
    with pytest.raises(ValueError, match="data.root: scoring a predictions file needs the dataset"):
        _evaluate(eval_module, tmp_path / "d", [f"predictions={empty}"])
    with pytest.raises(ValueError, match="data.root: no dataset at .*missing_dataset"):
        _evaluate(
            eval_module,
            tmp_path / "e",
            [f"predictions={empty}", f"data.root={tmp_path / 'missing_dataset'}"],
        )
    stray = tmp_path / "stray.ckpt"
    stray.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="run_config: no config.yaml next to the checkpoint"):
        _evaluate(eval_module, tmp_path / "f", [f"ckpt_path={stray}"])


@pytest.fixture(scope="module")
def smoke_checkpoint(train_module, tiny_datasets, tmp_path_factory):
    """experiment=coords debug=smoke: a few steps on the session's tiny instance dataset."""
    overrides = [
        "experiment=coords",
        "debug=smoke",
        f"data.sources.synthetic.root={tiny_datasets['instance']}",
        "test=false",
    ]
    result = train_module.train(
        compose_train_config(overrides, tmp_path_factory.mktemp("smoke_coords"))
    )
    return Path(result["checkpoint"])


def test_a_smoke_trained_checkpoint_evaluates_end_to_end_and_writes_every_file(
    eval_module, smoke_checkpoint, datasets, tmp_path
):
    out = tmp_path / "eval"
    result = _evaluate(
        eval_module,
        out,
        [
            f"ckpt_path={smoke_checkpoint}",
            "grasp=true",
            "grasping.count=40",
            "grasping.top_k=3",
            "grasping.collision=fast",
            "torch_threads=1",
            "estimator.ransac_iterations=32",
        ],
    )
    metrics = result.metrics
    names = {str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()}
    assert (
        EXPECTED_FILES | {"grasp_success_vs_error.png", "predictions.csv", "estimates.json"}
        <= names
    )
    assert any(name.startswith("qualitative/") for name in names)
    assert set(metrics["files"]) <= names
    assert metrics["level"] == "instance" and metrics["settings"]["refine"] == "icp"
    assert metrics["summary"]["targets"] > 0
    assert set(metrics["timing"]["ms_per_image"]) == {"network", "fitting", "refinement", "total"}
    grasp = metrics["grasp"]
    assert (
        grasp["mu"] == pytest.approx([0.2, 0.4, 0.6, 0.8, 1.0, 1.2])
        and grasp["planning_ms_per_image"] > 0
    )
    records = json.loads((out / "estimates.json").read_text())
    assert records and all(r["success"] or r["failure_reason"] for r in records)
    # The written results file is scored the same way in predictions mode.
    assert len(read_bop_results(out / "predictions.csv")) == sum(r["success"] for r in records)
    root = Path(metrics["settings"]["dataset"])
    assert root == datasets["instance"]
    again = _evaluate(
        eval_module,
        tmp_path / "again",
        [f"predictions={out / 'predictions.csv'}", f"data.root={root}"],
    )
    for name in ("add_s_0.1d", "5deg5cm", "ar_mssd", "ar_mspd"):
        assert again.metrics["summary"][name] == pytest.approx(metrics["summary"][name])


def _run_copy(checkpoint: Path, directory: Path, edit) -> Path:
    """The checkpoint in a copy of its run directory whose config.yaml ``edit`` changed."""
    import shutil

    from omegaconf import OmegaConf

    run = checkpoint.parent.parent
    (directory / "checkpoints").mkdir(parents=True)
    shutil.copy(checkpoint, directory / "checkpoints" / checkpoint.name)
    config = OmegaConf.load(run / "config.yaml")
    edit(config)
    OmegaConf.save(config, directory / "config.yaml")
    return directory / "checkpoints" / checkpoint.name


def test_a_checkpoint_records_its_model_class_and_object_classes(smoke_checkpoint, datasets):
    import torch

    from posenet.data import SceneDataset

    record = torch.load(smoke_checkpoint, map_location="cpu", weights_only=True)["posenet"]
    assert record["model"] == "posenet.models.dense_coords.DenseCoords"
    expected = sorted(SceneDataset(datasets["instance"]).models)
    assert record["classes"] == {"classes": "object", "object_ids": expected}


def test_evaluation_uses_the_recorded_classes_when_the_run_dataset_moved(
    eval_module, smoke_checkpoint, datasets, tmp_path
):
    def moved(config):
        config.data.sources.synthetic.root = str(tmp_path / "gone")

    ckpt = _run_copy(smoke_checkpoint, tmp_path / "run", moved)
    options = ["data.limit=1", "refine=none", "estimator.ransac_iterations=16", "torch_threads=1"]
    here = _evaluate(
        eval_module,
        tmp_path / "a",
        [f"ckpt_path={ckpt}", f"data.root={datasets['instance']}"] + options,
    )
    original = _evaluate(eval_module, tmp_path / "b", [f"ckpt_path={smoke_checkpoint}", *options])
    assert here.metrics["summary"] == original.metrics["summary"]


def test_a_checkpoint_of_another_model_than_its_config_says_is_refused(
    eval_module, smoke_checkpoint, tmp_path
):
    def nocs(config):
        config.model._target_ = "posenet.models.nocs.Nocs"

    ckpt = _run_copy(smoke_checkpoint, tmp_path / "run", nocs)
    with pytest.raises(ValueError, match="holds a posenet.models.dense_coords.DenseCoords"):
        _evaluate(eval_module, tmp_path / "out", [f"ckpt_path={ckpt}"])


@pytest.mark.parametrize(
    "option, message",
    [
        ("data.min_visible_fraction=2.0", "data.min_visible_fraction: expected a fraction"),
        ("grasping.category_shape=cad", "grasping.category_shape: expected one of"),
        ("bop.points=faces", "bop.points: expected one of"),
        ("refine=always", "refine: expected one of"),
        ("device=tpu", "device: expected cpu"),
    ],
)
def test_bad_options_are_refused_before_any_work(
    eval_module, smoke_checkpoint, tmp_path, option, message
):
    out = tmp_path / "out"
    with pytest.raises(ValueError, match=message):
        _evaluate(eval_module, out, [f"ckpt_path={smoke_checkpoint}", "grasp=true", option])
    assert not out.exists() or not any(out.iterdir())


def test_the_python_api_evaluates_a_checkpoint_and_scores_its_results_file(
    smoke_checkpoint, datasets, tmp_path
):
    from posenet.evaluation import evaluate_checkpoint, score_results_file

    options = ["data.limit=2", "refine=none", "num_qualitative=0", "progress=false"]
    result = evaluate_checkpoint(smoke_checkpoint, options, output_dir=tmp_path / "a")
    assert result.output_dir == tmp_path / "a" and (tmp_path / "a" / "metrics.json").is_file()
    assert result.metrics["level"] == "instance" and result.metrics["summary"]["targets"] > 0
    scored = score_results_file(
        result.metrics["settings"]["predictions_file"],
        datasets["instance"],
        ["data.limit=2", "num_qualitative=0"],
        output_dir=tmp_path / "b",
    )
    for name in ("add_s_0.1d", "ar_mssd", "ar_mspd"):
        assert scored.metrics["summary"][name] == pytest.approx(result.metrics["summary"][name])


def test_eval_py_refuses_in_one_line_and_exits_non_zero(tmp_path):
    import subprocess
    import sys

    done = subprocess.run(
        [
            sys.executable,
            str(REPO_ROOT / "eval.py"),
            f"ckpt_path={tmp_path / 'nothing.ckpt'}",
            f"hydra.run.dir={tmp_path / 'run'}",
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
    )
    assert done.returncode == 2
    assert done.stderr.strip().splitlines()[-1].startswith("eval.py: ckpt_path: no checkpoint at")
    assert "Traceback" not in done.stderr
    assert not (tmp_path / "run").exists()


# ------------------------------------------------------------------ external detections
DETECTION_OPTIONS = ["refine=none", "estimator.ransac_iterations=16", "torch_threads=1"]


def _target_detections(root: Path, jitter: float = 0.0, score: float = 1.0, as_bop: bool = False):
    """One BOP detection per target of the test split (visible box, file order = object order),
    the boxes moved and scaled by up to ``jitter`` of their size (seeded). ``as_bop``: as BOP
    defines a detection instead, an amodal box and the visible mask as a compressed RLE; the box
    is the object's full box grown by 20% on every side, as for an occluded object (the test
    split's objects are rarely occluded), so that only the mask tells the visible part."""
    from posenet.data import SceneDataset
    from posenet.data.coco_rle import mask_to_rle

    rng = np.random.default_rng(0)
    scenes = SceneDataset(root, split="test")
    records = []
    for index in range(len(scenes)):
        item = scenes[index]
        for obj in item["objects"]:
            if obj["visib_fract"] < 0.1:
                continue
            x, y, w, h = (float(v) for v in obj["bbox_obj" if as_bop else "bbox_visib"])
            if as_bop:
                x, y, w, h = x - 0.2 * w, y - 0.2 * h, 1.4 * w, 1.4 * h
            dx, dy, sw, sh = rng.uniform(-jitter, jitter, 4)
            record = {
                "scene_id": int(item["scene_id"]),
                "image_id": 0,
                "category_id": int(obj["obj_id"]),
                "bbox": [x + dx * w, y + dy * h, w * (1 + sw), h * (1 + sh)],
                "score": score,
                "time": 0.01,
            }
            if as_bop:
                visible = np.asarray(item["mask"]) == int(obj["instance_id"])
                record["segmentation"] = mask_to_rle(visible, compressed=True)
            records.append(record)
    return records, scenes


def test_detections_of_the_ground_truth_boxes_reproduce_the_ground_truth_evaluation(
    eval_module, smoke_checkpoint, datasets, tmp_path
):
    from posenet.data.bop_detections import write_bop_detections

    # As BOP gives them: amodal boxes with visible masks; the crops are made around the masks'
    # boxes, which are the ground truth's visible boxes.
    records, _ = _target_detections(datasets["instance"], as_bop=True)
    other_image = dict(records[0], scene_id=999)  # not in the evaluated split: ignored
    path = write_bop_detections(tmp_path / "gt_boxes.json", [*records, other_image])
    ckpt = f"ckpt_path={smoke_checkpoint}"
    truth = _evaluate(eval_module, tmp_path / "truth", [ckpt, *DETECTION_OPTIONS])
    detected = _evaluate(
        eval_module, tmp_path / "detected", [ckpt, f"detections={path}", *DETECTION_OPTIONS]
    )
    assert truth.metrics["summary"]["estimated"] > 0
    assert detected.metrics["summary"] == truth.metrics["summary"]
    assert detected.metrics["per_object"] == truth.metrics["per_object"]
    assert truth.metrics["settings"]["crops"] == "ground-truth boxes"
    settings = detected.metrics["settings"]
    assert settings["crops"] == f"detections {path}"
    assert (settings["detections_read"], settings["detections_used"]) == (
        len(records) + 1,
        len(records),
    )
    assert settings["detections_ignored"] == 1
    assert "- crops: ground-truth boxes" in (tmp_path / "truth" / "metrics.md").read_text()
    table = (tmp_path / "detected" / "metrics.md").read_text()
    assert f"- crops: detections {path}" in table and "- detections_ignored: 1" in table
    estimates = json.loads((tmp_path / "detected" / "estimates.json").read_text())
    assert [r["detection_index"] for r in estimates] == list(range(len(records)))


def test_jittered_detections_with_false_positives_and_a_missed_target(
    eval_module, smoke_checkpoint, datasets, tmp_path
):
    from posenet.data.bop_detections import write_bop_detections

    records, scenes = _target_detections(datasets["instance"], jitter=0.1, score=0.9)
    missed = records.pop(0)  # its target gets no detection: a miss
    false_positives = [
        # Per image, a low-scored box on a corner claiming one of the image's objects: an extra
        # estimate, which BOP does not evaluate (the true detection ranks first).
        dict(record, bbox=[0.0, 0.0, 12.0, 12.0], score=0.5)
        for record in {r["scene_id"]: r for r in records}.values()
    ]
    path = write_bop_detections(tmp_path / "jittered.json", [*records, *false_positives])
    out = tmp_path / "out"
    metrics = _evaluate(
        eval_module,
        out,
        [f"ckpt_path={smoke_checkpoint}", f"detections={path}", *DETECTION_OPTIONS],
    ).metrics
    total = len(records) + 1
    summary = metrics["summary"]
    assert summary["targets"] == total and summary["estimated"] <= total - 1
    name = scenes.models[missed["category_id"]].name
    assert metrics["per_object"][name]["estimated"] == 0
    assert metrics["per_object"][name]["add_s_0.1d"] == 0.0
    used = len(records) + len(false_positives)
    assert metrics["settings"]["detections_used"] == used
    # Every detection is one estimate; every successful one is a row of the BOP CSV.
    estimates = json.loads((out / "estimates.json").read_text())
    assert len(estimates) == used and any(r["success"] for r in estimates)
    rows = read_bop_results(out / "predictions.csv")
    assert sorted(row.score for row in rows) == sorted(
        r["score"] for r in estimates if r["success"]
    )


def test_bad_detections_are_refused_naming_the_option_file_and_record(
    eval_module, smoke_checkpoint, datasets, tmp_path
):
    from posenet.data.bop_detections import write_bop_detections

    records, _ = _target_detections(datasets["instance"])
    with pytest.raises(ValueError, match="detections: no detections file at .*none.json"):
        _evaluate(
            eval_module,
            tmp_path / "a",
            [f"ckpt_path={smoke_checkpoint}", f"detections={tmp_path / 'none.json'}"],
        )
    path = write_bop_detections(tmp_path / "d.json", records)
    csv = _ground_truth_csv(tmp_path / "gt.csv", _images(datasets["instance"]))
    with pytest.raises(ValueError, match="detections: external detections are cropped for a"):
        _evaluate(
            eval_module,
            tmp_path / "b",
            [f"predictions={csv}", f"data.root={datasets['instance']}", f"detections={path}"],
        )
    unknown = write_bop_detections(
        tmp_path / "unknown.json", [*records, dict(records[0], category_id=424242)]
    )
    with pytest.raises(
        ValueError,
        match=f"detections: .*unknown.json record {len(records)}: category_id 424242 is no obj_id",
    ):
        _evaluate(
            eval_module,
            tmp_path / "c",
            [f"ckpt_path={smoke_checkpoint}", f"detections={unknown}", *DETECTION_OPTIONS],
        )
