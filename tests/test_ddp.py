"""Distributed training through Lightning's DDP strategy on 2 CPU processes (gloo)."""

from __future__ import annotations

import csv
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from training_setup import REPO_ROOT


def _train(run_dir: Path, root: Path, *extra: str) -> subprocess.CompletedProcess:
    command = [
        sys.executable,
        str(REPO_ROOT / "train.py"),
        "experiment=nocs",
        "debug=smoke",
        f"data.sources.synthetic.root={root}",
        f"hydra.run.dir={run_dir}",
        "logger=csv",
        *extra,
    ]
    env = dict(os.environ, PYOPENGL_PLATFORM="egl", WANDB_MODE="offline")
    return subprocess.run(command, capture_output=True, text=True, timeout=300, env=env)


def _test_metrics(run_dir: Path) -> dict[str, float]:
    with open(run_dir / "csv" / "metrics.csv") as handle:
        rows = [row for row in csv.DictReader(handle) if row.get("test/count")]
    assert len(rows) == 1
    return {k: float(v) for k, v in rows[0].items() if k.startswith("test/") and v}


@pytest.mark.slow
@pytest.mark.xdist_group("tiny_datasets")
def test_ddp_on_two_cpu_processes_trains_reduces_metrics_and_writes_one_checkpoint(
    tiny_datasets, tmp_path
):
    single = _train(tmp_path / "single", tiny_datasets["nocs"])
    assert single.returncode == 0, single.stderr[-2000:]
    ddp = _train(
        tmp_path / "ddp",
        tiny_datasets["nocs"],
        "trainer=ddp",
        "trainer.devices=2",
        "trainer.accelerator=cpu",
    )
    assert ddp.returncode == 0, ddp.stderr[-2000:]
    assert "All distributed processes registered. Starting with 2 processes" in ddp.stderr
    # Rank 0 alone writes the checkpoints: one last.ckpt, no rank-suffixed copies.
    names = sorted(p.name for p in (tmp_path / "ddp" / "checkpoints").iterdir())
    assert "last.ckpt" in names and not any("-v" in name for name in names), names
    # The test metrics are reduced over both processes: each rank scores half of the crops
    # (the distributed sampler pads the odd one), and the logged count is their sum.
    n = _test_metrics(tmp_path / "single")["test/count"]
    assert n >= 2
    assert _test_metrics(tmp_path / "ddp")["test/count"] == 2 * math.ceil(n / 2)
