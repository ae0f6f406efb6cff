"""Run directories (issue 18, item 2): one per run, and never shared.

Two runs started in the same second used to get one directory (``%Y-%m-%d_%H-%M-%S``) and mixed
their configs, checkpoints and metrics. Names now carry the microseconds and the process id, and
train.py and eval.py refuse a directory that holds another run's files.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from datetime import datetime
from pathlib import Path

import pytest
from omegaconf import OmegaConf
from training_setup import CONFIG_DIR, REPO_ROOT, compose_train_config

# Imported before any test renders: torch's lazy import of triton crashes (SIGSEGV) once Mesa's
# llvmpipe is loaded in the process.
from posenet.evaluation import score_results_file
from posenet.run_files import RUN_NAME_TIME_FORMAT, claim_run_directory, unique_run_name

# Composes both entry points' Hydra configs with the clock stopped, as if both processes started
# in the same microsecond, and prints the directories Hydra would create.
_NAMES_CHILD = f"""
import os
from datetime import datetime

from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from posenet.run_files import register_run_name_resolver

register_run_name_resolver()
frozen = datetime(2025, 1, 31, 12, 0, 0, 123456)
with initialize_config_dir(config_dir={str(CONFIG_DIR)!r}, version_base="1.3"):
    # After Hydra's own ``now`` is registered (by the initialisation).
    OmegaConf.register_new_resolver("now", frozen.strftime, replace=True)
    for name in ("train", "eval"):
        hydra = compose(name, return_hydra_config=True).hydra
        print(os.getpid(), hydra.run.dir, hydra.sweep.dir)
"""


def test_two_processes_started_in_the_same_microsecond_get_two_directories():
    children = [
        subprocess.Popen(
            [sys.executable, "-c", _NAMES_CHILD],
            cwd=REPO_ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(2)
    ]
    lines = []
    for child in children:
        out, err = child.communicate(timeout=120)
        assert child.returncode == 0, err[-3000:]
        lines += [line.split() for line in out.strip().splitlines()]
    assert len(lines) == 4
    for (pid, run_dir, sweep_dir), kind in zip(lines, ["nocs", "eval"] * 2, strict=True):
        assert run_dir == f"outputs/{kind}/2025-01-31_12-00-00.123456-{pid}"
        assert sweep_dir == f"multirun/{kind}/2025-01-31_12-00-00.123456-{pid}"
    run_dirs = [run_dir for _, run_dir, _ in lines]
    assert len(set(run_dirs)) == 4


def test_names_sort_by_start_time_and_match_the_python_api():
    early = unique_run_name(datetime(2025, 1, 31, 9, 59, 59, 999999))
    late = unique_run_name(datetime(2025, 1, 31, 10, 0, 0, 5))
    assert early.startswith("2025-01-31_09-59-59.999999-")
    assert late.startswith("2025-01-31_10-00-00.000005-")
    assert sorted([late, early]) == [early, late]
    stamp = early.rsplit("-", 1)[0]
    assert datetime.strptime(stamp, RUN_NAME_TIME_FORMAT) == datetime(
        2025, 1, 31, 9, 59, 59, 999999
    )


@pytest.mark.xdist_group("tiny_datasets")
def test_eval_py_started_twice_at_once_writes_two_directories(tmp_path, tiny_datasets):
    """The entry point registers the ``pid`` resolver that the run directory names use."""
    from posenet.metrics.bop import write_bop_results

    # An empty results file: every target a miss, scored quickly, written to the run directory.
    empty = write_bop_results(tmp_path / "empty.csv", [])
    command = [
        sys.executable,
        str(REPO_ROOT / "eval.py"),
        f"predictions={empty}",
        f"data.root={tiny_datasets['instance']}",
        "num_qualitative=0",
        "progress=false",
    ]
    children = [
        subprocess.Popen(
            command, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
        )
        for _ in range(2)
    ]
    for child in children:
        _, err = child.communicate(timeout=240)
        assert child.returncode == 0, err[-3000:]
    made = sorted((tmp_path / "outputs" / "eval").iterdir())
    assert all((path / "metrics.json").is_file() for path in made)
    assert len(made) == 2
    pids = sorted(str(child.pid) for child in children)
    assert sorted(path.name.rsplit("-", 1)[1] for path in made) == pids
    for path in made:
        datetime.strptime(path.name.rsplit("-", 1)[0], RUN_NAME_TIME_FORMAT)
        assert (path / ".hydra" / "config.yaml").is_file()


# ------------------------------------------------------------------ evaluation
def _ground_truth_csv(root: Path, path: Path) -> Path:
    from posenet.data import SceneDataset
    from posenet.evaluation.scoring import evaluation_image
    from posenet.metrics.bop import BopResult, write_bop_results

    scenes = SceneDataset(root, split="test")
    images = [evaluation_image(scenes[i], i) for i in range(len(scenes))]
    rows = [
        BopResult(im.scene_id, im.im_id, t.obj_id, 1.0, t.R, t.t)
        for im in images
        for t in im.targets
    ]
    return write_bop_results(path, rows)


def test_a_second_evaluation_into_the_same_directory_is_refused(tiny_datasets, tmp_path):
    root = tiny_datasets["instance"]
    predictions = _ground_truth_csv(root, tmp_path / "gt.csv")
    out = tmp_path / "eval"
    options = ["num_qualitative=0", "progress=false"]
    first = score_results_file(predictions, root, options, output_dir=out)
    metrics = (out / "metrics.json").read_bytes()
    assert json.loads(metrics)["summary"] == first.metrics["summary"]
    # The evaluation's own config.yaml records what it ran with, and claims the directory.
    assert OmegaConf.load(out / "config.yaml").predictions == str(predictions)
    with pytest.raises(ValueError) as refusal:
        score_results_file(predictions, root, [*options, "data.limit=1"], output_dir=out)
    message = str(refusal.value)
    assert message.startswith(f"paths.output_dir: {out} already holds another run")
    assert "config.yaml, metrics.json" in message and "\n" not in message
    # The first evaluation's files are intact.
    assert (out / "metrics.json").read_bytes() == metrics
    assert OmegaConf.load(out / "config.yaml").data.limit is None


@pytest.mark.parametrize("found", ["metrics.json", "config.yaml"])
def test_evaluation_refuses_a_directory_of_another_run_before_any_work(tmp_path, found):
    out = tmp_path / "run"
    out.mkdir()
    (out / found).write_text("{}\n")
    # Neither is readable: the refusal comes before the results file or the dataset is read.
    (tmp_path / "results.csv").write_text("not a BOP results file\n")
    (tmp_path / "dataset").mkdir()
    with pytest.raises(ValueError, match=f"paths.output_dir: {out} already holds another run"):
        score_results_file(tmp_path / "results.csv", tmp_path / "dataset", output_dir=out)
    assert sorted(p.name for p in out.iterdir()) == [found]
    assert (out / found).read_text() == "{}\n"


# ------------------------------------------------------------------ training
def test_training_refuses_the_directory_of_another_run(train_module, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "config.yaml").write_text("name: another_run\n")
    cfg = compose_train_config(["experiment=rotation_sanity", "debug=smoke"], out)
    with pytest.raises(ValueError, match=f"paths.output_dir: {out} already holds another run"):
        train_module.train(cfg)
    assert (out / "config.yaml").read_text() == "name: another_run\n"
    assert sorted(p.name for p in out.iterdir()) == ["config.yaml"]


def test_training_resumes_into_its_own_directory_only(train_module, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "config.yaml").write_text("name: the_interrupted_run\n")
    inside = out / "checkpoints" / "last.ckpt"
    elsewhere = tmp_path / "other" / "checkpoints" / "last.ckpt"
    cfg = compose_train_config(["experiment=rotation_sanity", f"ckpt_path={elsewhere}"], out)
    with pytest.raises(ValueError, match="already holds another run"):
        train_module._save_config(cfg, out)
    cfg = compose_train_config(["experiment=rotation_sanity", f"ckpt_path={inside}"], out)
    train_module._save_config(cfg, out)
    assert OmegaConf.load(out / "config.yaml").ckpt_path == str(inside)


def test_of_runs_claiming_one_directory_at_once_exactly_one_wins(tmp_path):
    out = tmp_path / "shared"
    outcomes: list[str] = []

    def claim(k: int) -> None:
        try:
            claim_run_directory(OmegaConf.create({"claimant": k}), out)
            outcomes.append(f"won {k}")
        except ValueError:
            outcomes.append("refused")

    threads = [threading.Thread(target=claim, args=(k,)) for k in range(8)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    winners = [o for o in outcomes if o.startswith("won")]
    assert len(winners) == 1 and outcomes.count("refused") == 7
    assert f"won {OmegaConf.load(out / 'config.yaml').claimant}" == winners[0]
    # No temporary file is left behind.
    assert [p.name for p in out.iterdir()] == ["config.yaml"]
