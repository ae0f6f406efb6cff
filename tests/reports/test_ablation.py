import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from posenet.reports.ablation import (
    DuplicateRunsError,
    MixedRunsError,
    error_statistics,
    find_runs,
    main,
    summarize_runs,
    write_summary,
)
from posenet.run_files import load_test_errors, save_test_errors

REPO_ROOT = Path(__file__).resolve().parents[2]


def _fake_run(
    directory: Path,
    representation: str,
    seed: int,
    errors_deg,
    name="rotation_sanity",
    loss="chordal",
):
    directory.mkdir(parents=True)
    OmegaConf.save(
        OmegaConf.create(
            {"name": name, "seed": seed, "model": {"rotation": representation, "loss": loss}}
        ),
        directory / "config.yaml",
    )
    errors = np.deg2rad(np.asarray(errors_deg, dtype=np.float64))
    save_test_errors(directory / "test_errors.npz", errors, np.linspace(0.0, np.pi, errors.size))
    return directory


def test_statistics_of_a_hand_made_error_list():
    stats = error_statistics(np.deg2rad(np.arange(1.0, 11.0)))
    # 1..10 deg: linear percentiles at ranks 0.9 * 9 = 8.1 and 0.99 * 9 = 8.91.
    assert stats["mean"] == pytest.approx(5.5)
    assert stats["median"] == pytest.approx(5.5)
    assert stats["p90"] == pytest.approx(9.1)
    assert stats["p99"] == pytest.approx(9.91)
    assert stats["max"] == pytest.approx(10.0)
    assert stats["share_above_30deg"] == 0.0
    stats = error_statistics(np.deg2rad([10.0, 20.0, 30.0, 40.0, 170.0]))
    assert stats["share_above_30deg"] == pytest.approx(40.0)  # 30 itself is not above 30
    assert stats["median"] == pytest.approx(30.0)
    with pytest.raises(ValueError, match="errors"):
        error_statistics(np.array([0.1, np.nan]))


def test_summary_mean_and_std_over_seeds(tmp_path):
    _fake_run(tmp_path / "0", "rot6d", 0, [1.0, 2.0, 3.0, 4.0])
    _fake_run(tmp_path / "1", "rot6d", 1, [3.0, 4.0, 5.0, 6.0])
    _fake_run(tmp_path / "2", "euler", 0, [10.0, 20.0, 40.0, 170.0])
    (tmp_path / "3").mkdir()
    OmegaConf.save(OmegaConf.create({"name": "rotation_sanity"}), tmp_path / "3" / "config.yaml")
    runs, skipped = find_runs(tmp_path)
    summary = summarize_runs(runs, skipped)
    assert [row["representation"] for row in summary.rows] == ["euler", "rot6d"]  # table order
    rot6d = summary.rows[1]
    assert rot6d["runs"] == 2 and rot6d["seeds"] == [0, 1]
    # Run means 2.5 and 4.5: mean 3.5, sample std sqrt(2); maxima 4 and 6.
    assert rot6d["mean_mean"] == pytest.approx(3.5)
    assert rot6d["mean_std"] == pytest.approx(np.sqrt(2.0))
    assert rot6d["max_mean"] == pytest.approx(5.0)
    euler = summary.rows[0]
    assert euler["share_above_30deg_mean"] == pytest.approx(50.0)
    assert euler["mean_std"] is None  # a single run has no spread
    assert skipped == [tmp_path / "3"]

    paths = write_summary(summary, tmp_path / "report")
    with open(paths["csv"]) as file:
        rows = list(csv.DictReader(file))
    assert [r["representation"] for r in rows] == ["euler", "rot6d"]
    assert float(rows[1]["mean_mean"]) == pytest.approx(3.5)
    payload = json.loads(paths["json"].read_text())
    assert len(payload["runs"]) == 3 and payload["skipped"] == [str(tmp_path / "3")]
    markdown = paths["markdown"].read_text()
    assert "| rot6d | 2 | 3.50 ± 1.41 |" in markdown
    assert str(tmp_path / "2") in markdown
    for kind in ("cdf", "error_vs_angle"):
        assert paths[kind].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("field", ["name", "loss"])
def test_summary_refuses_mixed_runs(tmp_path, field):
    _fake_run(tmp_path / "0", "rot6d", 0, [1.0, 2.0])
    other = {"name": "rotation_pose"} if field == "name" else {"loss": "geodesic"}
    _fake_run(tmp_path / "1", "rot9d", 0, [1.0, 2.0], **other)
    runs, _ = find_runs(tmp_path)
    with pytest.raises(MixedRunsError, match="rotation_pose" if field == "name" else "geodesic"):
        summarize_runs(runs)
    assert main([str(tmp_path)]) == 2


def test_summary_refuses_different_test_sets(tmp_path):
    _fake_run(tmp_path / "0", "rot6d", 0, [1.0, 2.0])
    _fake_run(tmp_path / "1", "rot9d", 0, [1.0, 2.0, 3.0])
    with pytest.raises(MixedRunsError, match="test set"):
        summarize_runs(find_runs(tmp_path)[0])


def test_a_copied_run_folder_is_refused_naming_both_folders(tmp_path):
    _fake_run(tmp_path / "0", "rot6d", 0, [1.0, 2.0, 3.0])
    _fake_run(tmp_path / "1", "rot6d", 1, [2.0, 3.0, 5.0])
    shutil.copytree(tmp_path / "1", tmp_path / "1 copy")
    # Counted as a third seed, the copy would shrink the std of the mean error from 1.178 deg
    # (runs 2.0 and 3.333) to 0.770 deg.
    with pytest.raises(DuplicateRunsError) as info:
        summarize_runs(find_runs(tmp_path)[0])
    message = str(info.value)
    assert f"{tmp_path / '1'} and {tmp_path / '1 copy'}" in message
    assert "the same configuration (seed 1)" in message
    assert main([str(tmp_path)]) == 2
    assert not (tmp_path / "summary.json").exists()


def _sweep_run(directory: Path, seed: int, errors_deg) -> None:
    """A run as train.py writes it: the resolved config names the run's own directory."""
    directory.mkdir(parents=True)
    config = {
        "name": "rotation_sanity",
        "seed": seed,
        "model": {"rotation": "rot6d", "loss": "chordal"},
        "paths": {"output_dir": str(directory)},
    }
    OmegaConf.save(OmegaConf.create(config), directory / "config.yaml")
    errors = np.deg2rad(np.asarray(errors_deg, dtype=np.float64))
    save_test_errors(directory / "test_errors.npz", errors, np.linspace(0.0, np.pi, errors.size))


def test_two_identical_sweeps_under_one_parent_are_refused(tmp_path):
    # The second sweep repeats the first's configurations (only its directories differ); its
    # errors differ a little, as a nondeterministic GPU run's would.
    for sweep, shift in (("2025-01-01_10-00-00", 0.0), ("2025-01-01_11-00-00", 0.5)):
        for seed in (0, 1):
            _sweep_run(tmp_path / sweep / str(seed), seed, [1.0 + seed + shift, 4.0, 9.0])
    with pytest.raises(DuplicateRunsError) as info:
        summarize_runs(find_runs(tmp_path)[0])
    first = tmp_path / "2025-01-01_10-00-00" / "0"
    second = tmp_path / "2025-01-01_11-00-00" / "0"
    assert f"{first} and {second}" in str(info.value) and "seed 0" in str(info.value)
    # Each sweep alone is summarised.
    assert summarize_runs(find_runs(tmp_path / "2025-01-01_10-00-00")[0]).rows[0]["runs"] == 2


def test_identical_test_errors_are_refused_even_under_an_edited_config(tmp_path):
    _fake_run(tmp_path / "a", "rot6d", 0, [1.0, 2.0, 3.0])
    _fake_run(tmp_path / "b", "rot6d", 7, [1.0, 2.0, 3.0])  # a copy whose seed was edited
    with pytest.raises(DuplicateRunsError, match=r"/a and .*/b are one run twice \(identical"):
        summarize_runs(find_runs(tmp_path)[0])


def test_missing_and_corrupt_inputs_name_the_path(tmp_path):
    with pytest.raises(ValueError, match="no finished run"):
        find_runs(tmp_path)
    with pytest.raises(ValueError, match="no such directory"):
        find_runs(tmp_path / "absent")
    bad = tmp_path / "broken.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="broken.npz"):
        load_test_errors(bad)


@pytest.mark.slow
def test_real_miniature_sweep_gives_one_row_per_representation(tmp_path):
    """A real multirun of train.py (a few steps per run), then the report's command line on it."""
    sweep = tmp_path / "sweep"
    command = [
        sys.executable,
        "train.py",
        "-m",
        "experiment=rotation_sanity",
        "debug=smoke",
        "model.rotation=euler,rot9d",
        "seed=0,1",
        "trainer.max_steps=3",
        "data.test_size=300",
        "~callbacks.progress_bar",
        "~callbacks.lr_monitor",
        f"hydra.sweep.dir={sweep}",
    ]
    done = subprocess.run(command, cwd=REPO_ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.count("checkpoint: ") == 4
    assert main([str(sweep)]) == 0  # python -m posenet.reports.ablation <sweep>
    payload = json.loads((sweep / "summary.json").read_text())
    assert [(row["representation"], row["seeds"]) for row in payload["rows"]] == [
        ("euler", [0, 1]),
        ("rot9d", [0, 1]),
    ]
    assert {Path(run["path"]).name for run in payload["runs"]} == {"0", "1", "2", "3"}
    for run in payload["runs"]:
        config = OmegaConf.load(Path(run["path"]) / "config.yaml")
        assert (config.model.rotation, config.seed) == (run["representation"], run["seed"])
        errors, angles = load_test_errors(Path(run["path"]) / "test_errors.npz")
        assert errors.shape == angles.shape == (300,)
        assert run["max"] == pytest.approx(np.rad2deg(errors.max()))
    row = payload["rows"][0]
    maxima = [run["max"] for run in payload["runs"] if run["representation"] == "euler"]
    assert row["max_mean"] == pytest.approx(np.mean(maxima)) and row["max_std"] == pytest.approx(
        np.std(maxima, ddof=1)
    )
    assert payload["test_samples"] == 300 and payload["experiment"] == "rotation_sanity"
    assert "Runs read (4)" in (sweep / "summary.md").read_text()
