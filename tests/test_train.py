"""train.py and the Hydra configs: composition, smoke fits, checkpoints, resume and errors."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra.errors import ConfigCompositionException
from hydra.utils import instantiate
from omegaconf import OmegaConf
from training_setup import compose_train_config

from posenet.geometry.rotations import REPRESENTATIONS
from posenet.run_files import load_run_config, load_test_errors

EXPERIMENTS = ["nocs", "coords", "direct", "rotation_sanity", "rotation_pose", "rotation_points"]


def _metrics_steps(output_dir: Path, column: str) -> list[int]:
    with open(output_dir / "csv" / "metrics.csv") as file:
        return [int(row["step"]) for row in csv.DictReader(file) if row.get(column)]


@pytest.mark.parametrize("debug", [None, "smoke"])
@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_every_experiment_composes_and_instantiates(experiment, debug, tmp_path):
    overrides = [f"experiment={experiment}"] + ([f"debug={debug}"] if debug else [])
    cfg = compose_train_config(overrides, tmp_path, data_dir=tmp_path / "data")
    assert cfg.name == experiment
    model = instantiate(cfg.model)
    datamodule = instantiate(cfg.data)
    callbacks = [instantiate(c) for c in cfg.callbacks.values()]
    loggers = [instantiate(c) for c in cfg.logger.values()]
    trainer = instantiate(cfg.trainer, callbacks=callbacks, logger=loggers)
    assert trainer.max_steps == cfg.trainer.max_steps
    assert type(model).__name__ in {
        "Nocs",
        "DenseCoords",
        "DirectPose",
        "RotationAutoencoder",
        "PointPose",
    }
    assert hasattr(datamodule, "train_dataloader")
    # Every interpolation resolves (paths, data sizes shared with the model).
    OmegaConf.to_container(cfg, resolve=True)


@pytest.mark.parametrize("representation", sorted(REPRESENTATIONS))
@pytest.mark.parametrize("experiment", ["rotation_sanity", "rotation_pose", "rotation_points"])
def test_the_sweep_composes_for_every_representation(experiment, representation, tmp_path):
    cfg = compose_train_config(
        [f"experiment={experiment}", f"model.rotation={representation}"], tmp_path
    )
    model = instantiate(cfg.model)
    head = model.head if experiment == "rotation_sanity" else model.rotation_head
    assert (
        head.representation == representation and head.dimension == REPRESENTATIONS[representation]
    )
    assert "test_errors" in cfg.callbacks


@pytest.mark.parametrize("experiment", ["nocs_gpu", "rotation_pose_gpu"])
def test_gpu_experiments_compose(experiment, tmp_path):
    cfg = compose_train_config([f"experiment={experiment}"], tmp_path)
    assert cfg.trainer.accelerator == "gpu" and cfg.data.crop.crop_size == 128
    model = instantiate(cfg.model)
    assert model.hparams.get("crop_size", 128) == 128
    instantiate(cfg.data)
    OmegaConf.to_container(cfg, resolve=True)


@pytest.mark.parametrize(
    "group, expected",
    [
        ("gpu", {"accelerator": "gpu", "precision": "32-true"}),
        ("ddp", {"strategy": "ddp", "sync_batchnorm": True}),
        ("bf16", {"accelerator": "gpu", "precision": "bf16-mixed"}),
        ("fp16", {"precision": "16-mixed"}),
    ],
)
def test_trainer_variants_compose(group, expected, tmp_path):
    cfg = compose_train_config(["experiment=nocs", f"trainer={group}"], tmp_path)
    for key, value in expected.items():
        assert cfg.trainer[key] == value


@pytest.mark.parametrize("logger", ["csv", "tensorboard", "wandb"])
def test_loggers_write_into_the_run_directory(logger, tmp_path):
    cfg = compose_train_config(["experiment=rotation_sanity", f"logger={logger}"], tmp_path)
    node = next(iter(cfg.logger.values()))
    assert Path(node.save_dir) == tmp_path
    if logger == "wandb":
        assert node.offline is True
    instantiate(node)


def test_a_config_typo_fails_with_hydras_message_naming_the_key(tmp_path):
    with pytest.raises(ConfigCompositionException, match="max_stepz"):
        compose_train_config(["experiment=rotation_sanity", "trainer.max_stepz=3"], tmp_path)
    with pytest.raises(ConfigCompositionException, match="rotaton"):
        compose_train_config(["experiment=rotation_sanity", "model.rotaton=rot6d"], tmp_path)
    with pytest.raises(ConfigCompositionException, match="experiment"):
        compose_train_config(["experiment=nocz"], tmp_path)


def test_an_unknown_representation_fails_before_any_data_is_made(train_module, tmp_path):
    cfg = compose_train_config(
        ["experiment=direct", "debug=smoke", "model.rotation=quat"],
        tmp_path / "run",
        tmp_path / "data",
    )
    with pytest.raises(
        ValueError, match=r"quat.*\['axis_angle', 'euler', 'quaternion', 'rot6d', 'rot9d'\]"
    ):
        train_module.train(cfg)
    assert not (tmp_path / "data").exists()


def test_a_missing_dataset_that_cannot_be_generated_names_the_path(train_module, tmp_path):
    missing = tmp_path / "nowhere"
    cfg = compose_train_config(
        [
            "experiment=coords",
            "debug=smoke",
            f"data.sources.synthetic.root={missing}",
            "~data.sources.synthetic.generate",
        ],
        tmp_path / "run",
    )
    with pytest.raises(ValueError, match=f"{missing}.*no 'generate' entry"):
        train_module.train(cfg)


def test_a_missing_checkpoint_names_the_path(train_module, tmp_path):
    cfg = compose_train_config(
        ["experiment=rotation_sanity", f"ckpt_path={tmp_path / 'gone.ckpt'}"], tmp_path
    )
    with pytest.raises(ValueError, match="gone.ckpt"):
        train_module.train(cfg)


def _sanity(tmp_path: Path, name: str, *extra: str):
    overrides = [
        "experiment=rotation_sanity",
        "trainer.max_steps=6",
        "trainer.val_check_interval=3",
        "trainer.log_every_n_steps=1",
        "data.val_size=64",
        "data.test_size=256",
        *extra,
    ]
    return compose_train_config(overrides, tmp_path / name)


def test_rotation_sanity_run_writes_its_config_errors_and_checkpoint(
    train_module, tmp_path, capsys
):
    result = train_module.train(_sanity(tmp_path, "a", "model.rotation=rot9d"))
    out = tmp_path / "a"
    assert f"checkpoint: {out / 'checkpoints' / 'last.ckpt'}" in capsys.readouterr().out
    assert Path(result["checkpoint"]) == out / "checkpoints" / "last.ckpt"
    config = load_run_config(out / "config.yaml")
    assert config.model.rotation == "rot9d" and config.paths.output_dir == str(out)
    errors, angles = load_test_errors(out / "test_errors.npz")
    assert errors.shape == angles.shape == (256,)
    # The recorded errors are the model's: recompute them from the checkpoint.
    from posenet.geometry.rotations import geodesic_distance
    from posenet.models.rotation_autoencoder import RotationAutoencoder

    model = RotationAutoencoder.load_from_checkpoint(result["checkpoint"]).eval()
    R = result["datamodule"].test_set.rotations
    with torch.no_grad():
        expected = geodesic_distance(model(R), R).double().numpy()
    np.testing.assert_allclose(errors, expected, atol=1e-6)


def test_same_seed_same_metrics_and_another_seed_differs(train_module, tmp_path):
    runs = {
        name: train_module.train(_sanity(tmp_path, name, f"seed={seed}"))
        for name, seed in (("a", 0), ("b", 0), ("c", 1))
    }
    errors = {name: load_test_errors(tmp_path / name / "test_errors.npz")[0] for name in runs}
    np.testing.assert_array_equal(errors["a"], errors["b"])
    assert (
        runs["a"]["metrics"]["test/rotation_error_deg"]
        == runs["b"]["metrics"]["test/rotation_error_deg"]
    )
    assert not np.array_equal(errors["a"], errors["c"])


def test_resume_continues_the_step_count(train_module, tmp_path):
    first = train_module.train(_sanity(tmp_path, "first", "trainer.max_steps=4", "test=false"))
    assert first["global_step"] == 4
    second = train_module.train(
        _sanity(
            tmp_path,
            "second",
            "trainer.max_steps=8",
            f"ckpt_path={first['checkpoint']}",
            "test=false",
        )
    )
    assert second["global_step"] == 8
    checkpoint = torch.load(first["checkpoint"], map_location="cpu", weights_only=True)
    assert (
        checkpoint["global_step"] == 4
    )  # last.ckpt holds the final state, not the last validation
    steps = _metrics_steps(tmp_path / "second", "train/loss")
    assert len(steps) == 4 and max(steps) == 7
    # The cosine schedule continues too: the learning rate at the end is the full run's.
    assert second["trainer"].optimizers[0].param_groups[0]["lr"] == pytest.approx(0.0, abs=1e-12)


SMOKE_RUNS = [("nocs", "rot6d"), ("coords", "rot6d"), ("rotation_points", "rot6d")] + [
    ("direct", r) for r in sorted(REPRESENTATIONS)
]


@pytest.mark.slow
@pytest.mark.xdist_group("tiny_datasets")
@pytest.mark.parametrize("experiment, representation", SMOKE_RUNS)
def test_smoke_fit(train_module, tiny_datasets, tmp_path, experiment, representation):
    dataset = tiny_datasets["nocs" if experiment == "nocs" else "instance"]
    overrides = [
        f"experiment={experiment}",
        "debug=smoke",
        f"data.sources.synthetic.root={dataset}",
    ]
    if experiment == "direct":
        overrides += [f"model.rotation={representation}", "model.encoder=small"]
    if experiment == "rotation_points":  # its own tiny data (rotation_pose's six objects)
        overrides[-1] = f"data.sources.synthetic.root={tmp_path / 'rotation_pose'}"
    result = train_module.train(compose_train_config(overrides, tmp_path))
    assert result["global_step"] == 4
    assert Path(result["checkpoint"]).is_file()
    metrics = result["metrics"]
    assert np.isfinite(metrics["train/loss"])
    assert {
        "val/acc_10deg10cm",
        "test/acc_10deg10cm",
        "test/acc_5deg5cm",
        "test/failure_rate",
    } <= set(metrics)

    # The checkpoint reloads to the same predictions.
    model = result["model"].eval()
    reloaded = type(model).load_from_checkpoint(result["checkpoint"]).eval()
    batch = next(iter(result["datamodule"].val_dataloader()))
    with torch.no_grad():
        if hasattr(
            model, "predict"
        ):  # dense models read their inputs (depth included) from the batch
            outputs = model.predict(batch), reloaded.predict(batch)
        else:
            outputs = (
                model(batch["rgb"], batch["class_index"]),
                reloaded(batch["rgb"], batch["class_index"]),
            )
        for a, b in zip(*outputs):
            torch.testing.assert_close(a, b)
