"""Training reliability (issue 18): the dataset a run asks for or none, damaged scenes found and
re-rendered, options refused before any work, a non-zero exit on SIGTERM / SIGINT with
last.ckpt written, and a resumed run that continues the uninterrupted one to the bit."""

from __future__ import annotations

import csv
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from lightning.pytorch import Callback
from training_setup import REPO_ROOT, compose_train_config, smoke_generate_config

from posenet.models.checkpointing import read_checkpoint


# ------------------------------------------------------------------ helpers
def _losses(run_dir: Path) -> dict[int, str]:
    """step -> train/loss as the CSV logger wrote it (the text, so equality is exact)."""
    with open(run_dir / "csv" / "metrics.csv") as file:
        return {int(r["step"]): r["train/loss"] for r in csv.DictReader(file) if r["train/loss"]}


def _weights(checkpoint: Path) -> dict[str, torch.Tensor]:
    return torch.load(checkpoint, map_location="cpu", weights_only=True)["state_dict"]


def _assert_same_weights(a: Path, b: Path) -> None:
    first, second = _weights(a), _weights(b)
    assert first.keys() == second.keys()
    different = [name for name in first if not torch.equal(first[name], second[name])]
    assert not different, f"{len(different)} tensors differ, first {different[0]}"


def _crops_config(dataset: Path, out: Path, *extra: str):
    overrides = [
        "experiment=nocs",
        "debug=smoke",
        f"data.sources.synthetic.root={dataset}",
        "test=false",
        *extra,
    ]
    return compose_train_config(overrides, out)


def _rotation_config(out: Path, *extra: str):
    overrides = [
        "experiment=rotation_sanity",
        "debug=smoke",
        "test=false",
        "data.batch_size=32",
        "data.val_size=32",
        *extra,
    ]
    return compose_train_config(overrides, out)


# ------------------------------------------------------------------ item 1: dataset agreement
@pytest.mark.slow
@pytest.mark.xdist_group("tiny_datasets")
@pytest.mark.parametrize(
    "override, named",
    [
        (
            "data.sources.synthetic.generate.num_scenes=16",
            r"num_scenes \(8 on disk, 16 asked for\)",
        ),
        ("data.sources.synthetic.generate.dataset.image_size=[32,48]", "dataset.image_size"),
        ("data.sources.synthetic.generate.seed=1", "seed"),
    ],
)
def test_a_dataset_other_than_the_generate_entry_asks_for_is_refused(
    train_module, tiny_datasets, tmp_path, override, named
):
    dataset = tiny_datasets["nocs"]
    before = sorted(p.name for p in (dataset / "scenes").iterdir())
    cfg = _crops_config(dataset, tmp_path / "run", override)
    with pytest.raises(ValueError) as refusal:
        train_module.train(cfg)
    message = str(refusal.value)
    assert message.startswith(f"sources.synthetic: the dataset at {dataset} differs")
    assert "delete" in message and "another folder" in message
    assert re.search(named, message)
    # Nothing trained, nothing generated into the dataset.
    assert not (tmp_path / "run" / "checkpoints").exists()
    assert sorted(p.name for p in (dataset / "scenes").iterdir()) == before


@pytest.mark.slow
@pytest.mark.xdist_group("tiny_datasets")
def test_the_generator_names_the_differing_keys_and_a_source_without_generate_is_used_as_is(
    tiny_datasets, tmp_path
):
    from posenet.data.datamodule import PoseDataModule
    from posenet.data.generate import dataset_mismatch, generate_dataset

    dataset = tiny_datasets["nocs"]
    generate = smoke_generate_config("nocs")
    config = dict(generate.dataset)
    assert dataset_mismatch(dataset, config, 0) == []
    other = {**config, "camera": {**config["camera"], "fx": 60.0}}
    assert dataset_mismatch(dataset, other, 3) == ["dataset.camera.fx", "seed"]
    with pytest.raises(
        ValueError, match=r"another config or seed \(differing: dataset\.camera\.fx, seed\)"
    ):
        generate_dataset(other, dataset, 8, seed=3, progress=False)
    # The same dataset with its generate entry, and any dataset without one, are used.
    for source in ({"generate": {**generate, "dataset": config}}, {}):
        module = PoseDataModule({"synthetic": {"root": str(dataset), **source}})
        module.prepare_data()


# ------------------------------------------------------------------ item 10: damaged scenes
@pytest.mark.slow
@pytest.mark.xdist_group("tiny_datasets")
def test_a_scene_that_lost_a_file_is_incomplete_and_the_generator_renders_it_again(
    tiny_datasets, tmp_path
):
    from posenet.data import SceneDataset, generate_dataset

    original = tiny_datasets["nocs"]
    root = tmp_path / "nocs"
    shutil.copytree(original, root)
    (root / "scenes" / "000003" / "rgb.png").unlink()
    with pytest.raises(ValueError, match=r"incomplete: 1 of 8 scenes .*first 000003"):
        SceneDataset(root)
    generate = smoke_generate_config("nocs")
    generate_dataset(generate.dataset, root, 8, seed=0, workers=1, progress=False)
    assert len(SceneDataset(root)) == 8
    # Rendered again from its seed: the bytes of the undamaged dataset.
    for name in ("rgb.png", "labels.npz", "meta.json"):
        rendered = (root / "scenes" / "000003" / name).read_bytes()
        assert rendered == (original / "scenes" / "000003" / name).read_bytes()


# ------------------------------------------------------------------ item 10: options
@pytest.mark.parametrize(
    "override, message",
    [
        ("data.batch_size=0", "data.batch_size: expected an integer >= 1, got 0"),
        ("data.batch_size=abc", "data.batch_size: expected an integer >= 1, got 'abc'"),
        ("data.eval_batch_size=0", "data.eval_batch_size: expected an integer >= 1, got 0"),
        ("trainer.max_steps=0", "trainer.max_steps: expected an integer >= 1 or -1, got 0"),
        ("seed=abc", "seed: expected an integer >= 0, got 'abc'"),
        ("seed=-1", "seed: expected an integer >= 0, got -1"),
        ("data.num_workers=-1", "data.num_workers: expected an integer >= 0, got -1"),
        ("data.epoch_size=0", "data.epoch_size: expected an integer >= 1 or null, got 0"),
    ],
)
def test_bad_options_are_refused_before_anything_is_written(
    train_module, tmp_path, override, message
):
    out, data = tmp_path / "run", tmp_path / "data"
    cfg = compose_train_config(["experiment=nocs", "debug=smoke", override], out, data)
    with pytest.raises(ValueError) as refusal:
        train_module.train(cfg)
    assert str(refusal.value) == message
    assert not out.exists() and not data.exists()


@pytest.mark.parametrize("damage", ["truncated", "garbage", "text", "unsafe", "no_state_dict"])
def test_an_unreadable_checkpoint_is_refused_naming_it_without_torchs_unsafe_hint(
    train_module, tmp_path, damage
):
    path = tmp_path / "last.ckpt"
    if damage == "garbage":
        path.write_bytes(b"this is not a checkpoint\n" * 10)
    elif damage == "text":
        path.write_bytes((REPO_ROOT / "README.md").read_bytes())
    elif damage == "unsafe":
        # A pickle that would call os.system: the weights-only reader refuses it.
        path.write_bytes(b"\x80\x02cos\nsystem\nq\x00X\x04\x00\x00\x00trueq\x01\x85q\x02Rq\x03.")
    else:
        torch.save({"state_dict": {"w": torch.zeros(1000)}, "global_step": 3}, path)
        if damage == "truncated":
            path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
        else:
            torch.save({"weights": torch.zeros(3)}, path)
    cfg = compose_train_config(
        ["experiment=rotation_sanity", f"ckpt_path={path}"], tmp_path / "run"
    )
    with pytest.raises(ValueError) as refusal:
        train_module.train(cfg)
    message = str(refusal.value)
    assert message.startswith(f"ckpt_path: {path} is not a")
    assert "weights_only" not in message and "Weights only" not in message
    assert "\n" not in message and not message.endswith("()")
    assert not (tmp_path / "run").exists()


def _train_command(run_dir: Path, *overrides: str) -> list[str]:
    return [
        sys.executable,
        "train.py",
        *overrides,
        f"hydra.run.dir={run_dir}",
        "~callbacks.progress_bar",
    ]


def _environment() -> dict[str, str]:
    return {**os.environ, "PYOPENGL_PLATFORM": "egl", "WANDB_MODE": "offline"}


@pytest.mark.slow
def test_the_command_line_prints_a_refusal_as_one_line_and_exits_2(tmp_path):
    done = subprocess.run(
        _train_command(tmp_path / "run", "experiment=rotation_sanity", "data.batch_size=0"),
        cwd=REPO_ROOT,
        env=_environment(),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr
    refusal = [line for line in done.stderr.splitlines() if line.startswith("train.py:")]
    assert refusal == ["train.py: data.batch_size: expected an integer >= 1, got 0"]
    # Nothing is left: not even the directory Hydra made for the run.
    assert not (tmp_path / "run").exists()


# ------------------------------------------------------------------ item 5: signals
@pytest.mark.slow
@pytest.mark.parametrize(
    "signum, status", [(signal.SIGTERM, 143), (signal.SIGINT, 130)], ids=["SIGTERM", "SIGINT"]
)
def test_a_run_stopped_by_a_signal_exits_non_zero_after_writing_last_ckpt(tmp_path, signum, status):
    run_dir = tmp_path / "run"
    last = run_dir / "checkpoints" / "last.ckpt"
    command = _train_command(
        run_dir,
        "experiment=rotation_sanity",
        "debug=smoke",
        "trainer.max_steps=1000000",
        "data.batch_size=32",
        "callbacks.model_checkpoint.last_every_n_train_steps=5",
    )
    process = subprocess.Popen(
        command,
        cwd=REPO_ROOT,
        env=_environment(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 240
        # last.ckpt appears at step 5: the run is stepping.
        while not last.is_file() and process.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        assert last.is_file(), "the run never reached step 5"
        periodic = read_checkpoint(last)["global_step"]
        process.send_signal(signum)
        stdout, stderr = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    assert process.returncode == status, stderr[-2000:]
    checkpoint = read_checkpoint(last)
    assert checkpoint["global_step"] >= periodic >= 5
    from posenet.models.rotation_autoencoder import RotationAutoencoder

    RotationAutoencoder.load_from_checkpoint(str(last))
    # Said on the console and in the run's log (Hydra's job logging).
    step = checkpoint["global_step"]
    stop = f"stopped by {signum.name} at step {step}; resume with ckpt_path={last}"
    assert stop in stdout + stderr
    assert stop in (run_dir / "train.log").read_text()


# ------------------------------------------------------------------ item 7: exact resume
# A run is stopped at step k without changing its configuration: the learning-rate schedule
# follows trainer.max_steps, so a run given max_steps=k is not the first k steps of the one given
# N and cannot be continued into it (its loss differs from step 2 on).
class _StopAt(Callback):
    """Stops the run after optimisation step ``step``: "sigterm" sends this process SIGTERM (as a
    scheduler would; Lightning stops and writes last.ckpt), "kill" raises at the start of the
    next step with save_on_exception off, so only the periodic last.ckpt of step ``step`` is
    left, as after a SIGKILL."""

    def __init__(self, step: int, how: str) -> None:
        self.step, self.how = step, how

    def on_train_batch_end(self, trainer, *args) -> None:
        if self.how == "sigterm" and trainer.global_step == self.step:
            os.kill(os.getpid(), signal.SIGTERM)

    def on_train_batch_start(self, trainer, *args) -> None:
        if self.how == "kill" and trainer.global_step == self.step:
            raise RuntimeError("killed")


def _stop_and_resume(train_module, make_config, tmp_path: Path, step: int, how: str) -> None:
    """Train ``make_config``'s run whole, and stopped at ``step`` (``how``) then resumed from its
    last.ckpt; assert the same losses step for step and the same final weights."""
    options = ["callbacks.model_checkpoint.last_every_n_train_steps=3"]
    if how == "kill":
        options.append("callbacks.model_checkpoint.save_on_exception=false")
    whole = train_module.train(make_config(tmp_path / "whole", *options))
    stopped = (train_module.TrainingInterrupted, RuntimeError)
    with pytest.raises(stopped) as stop:
        train_module.train(
            make_config(tmp_path / "first", *options), extra_callbacks=[_StopAt(step, how)]
        )
    if how == "sigterm":
        assert isinstance(stop.value, train_module.TrainingInterrupted)
        assert stop.value.signal == signal.SIGTERM and stop.value.step == step
    last = tmp_path / "first" / "checkpoints" / "last.ckpt"
    assert read_checkpoint(last)["global_step"] == step
    second = train_module.train(make_config(tmp_path / "second", *options, f"ckpt_path={last}"))
    assert second["global_step"] == whole["global_step"]
    _assert_same_weights(Path(whole["checkpoint"]), Path(second["checkpoint"]))
    first_losses = {s: v for s, v in _losses(tmp_path / "first").items() if s < step}
    resumed = {**first_losses, **_losses(tmp_path / "second")}
    assert resumed == _losses(tmp_path / "whole")


@pytest.mark.slow
@pytest.mark.xdist_group("tiny_datasets")
@pytest.mark.parametrize(
    "step, how",
    [(6, "sigterm"), (4, "sigterm"), (6, "kill")],
    ids=["mid_epoch", "epoch_end", "kill"],
)
def test_a_stopped_crops_run_resumes_exactly(train_module, tiny_datasets, tmp_path, step, how):
    # 16 samples per epoch in batches of 4: step 6 is mid-epoch, step 4 an epoch's end.
    dataset = tiny_datasets["nocs"]

    def config(out: Path, *extra: str):
        return _crops_config(dataset, out, "trainer.max_steps=10", *extra)

    _stop_and_resume(train_module, config, tmp_path, step, how)


@pytest.mark.parametrize("train_batches", [None, 4], ids=["one_epoch", "epochs_of_4"])
@pytest.mark.parametrize("how", ["sigterm", "kill"])
def test_a_stopped_rotation_run_resumes_exactly(train_module, tmp_path, train_batches, how):
    # By default train_batches follows trainer.max_steps (one epoch); with 4, step 6 is mid-epoch.
    extra = [] if train_batches is None else [f"data.train_batches={train_batches}"]

    def config(out: Path, *options: str):
        return _rotation_config(out, "trainer.max_steps=10", *extra, *options)

    _stop_and_resume(train_module, config, tmp_path, 6, how)


def test_random_states_are_restored_when_the_resumed_run_starts_training(tmp_path):
    from posenet.models.checkpointing import RandomStates

    states = RandomStates()
    torch.manual_seed(1)
    np.random.seed(2)
    random.seed(3)
    saved = states.state_dict()
    expected = (torch.rand(3), np.random.rand(3), random.random())
    # What torch.save / torch.load(weights_only=True) gives back.
    torch.save(saved, tmp_path / "states.pt")
    loaded = torch.load(tmp_path / "states.pt", weights_only=True)
    torch.manual_seed(10), np.random.seed(20), random.seed(30)
    states.load_state_dict(loaded)
    states.on_train_start(None, None)
    torch.testing.assert_close(torch.rand(3), expected[0], rtol=0, atol=0)
    np.testing.assert_array_equal(np.random.rand(3), expected[1])
    assert random.random() == expected[2]
