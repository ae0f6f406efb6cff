"""The benchmark runner and the fitting and ICP benchmarks in their quick configuration."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from benchmarks import bench_fitting, bench_icp, bench_inference, harness
from benchmarks import run as runner

REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def results_dir(tmp_path, monkeypatch):
    """Benchmark JSON goes to a temporary directory; thread settings are restored afterwards."""
    monkeypatch.setattr(harness, "RESULTS_DIR", tmp_path)
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    threads = torch.get_num_threads()
    yield tmp_path
    torch.set_num_threads(threads)


def _rows(path: Path) -> list[dict]:
    report = json.loads(path.read_text())
    assert report["machine"]["cores"] >= 1 and "torch" in report["machine"]["versions"]
    return [dict(zip(report["columns"], row)) for row in report["rows"]]


def test_milliseconds_per_item_is_the_median_time_over_the_items(monkeypatch):
    calls = []

    def fake_time_call(fn, repeats, sync):
        calls.append((repeats, sync))
        return 0.2  # seconds

    monkeypatch.setattr(harness, "time_call", fake_time_call)
    assert harness.milliseconds_per_item(lambda: None, items=4, repeats=3) == pytest.approx(50.0)
    assert calls == [(3, None)]  # nothing to synchronise on the CPU


def test_discovery_finds_every_benchmark_module_with_quick_options():
    found = runner.discover()
    assert {"fitting", "icp"} <= set(found)
    for name, path in found.items():
        assert path.name == f"bench_{name}.py"
    assert runner.quick_args(found["fitting"]) == bench_fitting.QUICK_ARGS
    assert runner.quick_args(found["icp"]) == bench_icp.QUICK_ARGS


def test_quick_args_must_be_a_literal_tuple_of_strings(tmp_path):
    missing = tmp_path / "bench_missing.py"
    missing.write_text("def main(argv=None):\n    pass\n")
    with pytest.raises(ValueError, match="QUICK_ARGS"):
        runner.quick_args(missing)
    wrong = tmp_path / "bench_wrong.py"
    wrong.write_text("QUICK_ARGS = ('--points', 10)\n")
    with pytest.raises(ValueError, match="QUICK_ARGS"):
        runner.quick_args(wrong)
    annotated = tmp_path / "bench_annotated.py"
    annotated.write_text("QUICK_ARGS: tuple[str, ...] = ('--points', '10')\n")
    assert runner.quick_args(annotated) == ("--points", "10")


def test_selection_keeps_the_given_order_and_rejects_unknown_names():
    available = ["data_generation", "fitting", "icp"]
    assert runner.select(available, None) == available
    assert runner.select(available, "icp, fitting") == ["icp", "fitting"]
    with pytest.raises(ValueError, match="data_generation, fitting, icp"):
        runner.select(available, "fitting,rendering")


def test_command_line_rejects_unknown_benchmarks_before_running_any():
    completed = subprocess.run(
        [sys.executable, "-m", "benchmarks.run", "--only", "nonexistent"],
        check=False,
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert completed.returncode == 2
    assert "--only: expected comma-separated names from" in completed.stderr
    assert "fitting" in completed.stderr and "icp" in completed.stderr


def test_numpy_reference_recovers_a_clean_similarity_exactly():
    problems = bench_fitting.make_problems(3, 400, outlier_ratio=0.0, seed=5)
    rng = np.random.default_rng(0)
    for b in range(3):
        # Without noise every sample is exact; the refit is Umeyama on all points.
        dst = problems.scale[b] * problems.src[b] @ problems.R[b].T + problems.t[b]
        scale, R, t, success, drawn = bench_fitting.numpy_ransac_umeyama(problems.src[b], dst, rng)
        assert success and drawn == 1
        np.testing.assert_allclose(scale, problems.scale[b], rtol=1e-10)
        np.testing.assert_allclose(R, problems.R[b], atol=1e-10)
        np.testing.assert_allclose(t, problems.t[b], atol=1e-10)


def test_quick_fitting_benchmark_reports_every_row_with_accurate_fits(results_dir):
    bench_fitting.main(list(bench_fitting.QUICK_ARGS))
    rows = _rows(results_dir / "fitting.json")
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    expected = {(n, "numpy", "cpu") for n in (1, 8)} | {(n, "open3d", "cpu") for n in (1, 8)}
    expected |= {(n, "posenet", d) for n in (1, 8) for d in devices}
    expected |= {(n, "umeyama on the true inliers", "cpu") for n in (1, 8)}
    assert {(r["objects"], r["implementation"], r["device"]) for r in rows} == expected
    for row in rows:
        timed = row["implementation"] != "umeyama on the true inliers"
        assert not timed or (math.isfinite(row["ms/object"]) and row["ms/object"] > 0)
        if row["implementation"] != "open3d":
            # 2 mm noise, 30% gross outliers: the corrected RANSAC finds the pose.
            assert row["success %"] == 100.0
            assert row["rotation err deg"] < 1.0 and row["translation err mm"] < 3.0
            assert row["scale err %"] < 1.0
    numpy_speed = [r["speedup vs numpy"] for r in rows if r["implementation"] == "numpy"]
    assert numpy_speed == [1.0, 1.0]
    scaling = _rows(results_dir / "fitting_scaling.json")
    assert [r["points"] for r in scaling] == [250, 500]
    assert all(len(r) == 2 + 2 * len(devices) for r in scaling)


def test_quick_icp_benchmark_matches_open3d_rmse(results_dir):
    bench_icp.main(list(bench_icp.QUICK_ARGS))
    rows = _rows(results_dir / "icp.json")
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    implementations = [("open3d", "cpu")] + [("posenet", d) for d in devices]
    expected = {
        (m, c, name, d) for m in bench_icp.METHODS for c in (1, 4) for name, d in implementations
    }
    assert {(r["method"], r["clouds"], r["implementation"], r["device"]) for r in rows} == expected
    for row in rows:
        assert math.isfinite(row["ms/cloud"]) and row["ms/cloud"] > 0
        reference = next(
            r
            for r in rows
            if (r["method"], r["clouds"], r["implementation"])
            == (row["method"], row["clouds"], "open3d")
        )
        # The same iterations from the same start reach the same fit (1 mm noise).
        assert row["rmse mm"] == pytest.approx(reference["rmse mm"], rel=0.02)
        if row["implementation"] == "posenet":
            assert row["iterations"] == 10
    scaling = _rows(results_dir / "icp_scaling.json")
    assert [(r["points"], r["method"]) for r in scaling] == [
        (p, m) for p in (1000, 2000) for m in bench_icp.METHODS
    ]


def test_a_published_section_shows_the_table_and_how_it_was_measured():
    from benchmarks.publish import render_section

    record = {
        "name": "icp_speed",
        "table": "| method | ms |\n|---|---|\n| posenet | 12.5 |",
        "command": "python -m benchmarks.bench_icp --clouds 1",
        "commit": "abc1234",
        "machine": {"cpu": "Test CPU", "cores": 2, "torch_threads": 1, "versions": {"torch": "9"}},
        "settings": {"points": 10000},
    }
    text = render_section(record)
    assert text.startswith("## icp_speed\n")
    assert "| posenet | 12.5 |" in text and "`points=10000`" in text
    assert "`python -m benchmarks.bench_icp --clouds 1`" in text and "`abc1234`" in text
    assert "Test CPU, 2 cores, torch threads 1, torch 9" in text
    with pytest.raises(ValueError, match="'table'"):
        render_section({"name": "x"})


def test_the_committed_results_pages_are_what_their_json_files_give(tmp_path, capsys):
    import json
    import shutil

    from benchmarks.publish import DOCS_RESULTS, main

    assert main(["--check"]) == 0, capsys.readouterr().out
    # A changed figure makes the page stale until it is published again.
    root = tmp_path / "results"
    shutil.copytree(DOCS_RESULTS, root)
    some = sorted((root / "evaluations").glob("*.json"))[0]
    record = json.loads(some.read_text())
    record["table"] += "\n| changed | 1 |"
    some.write_text(json.dumps(record))
    assert main(["--check", "--root", str(root)]) == 1
    assert main(["--root", str(root)]) == 0 and main(["--check", "--root", str(root)]) == 0


def test_quick_inference_benchmark_times_a_point_model_per_object(results_dir, tmp_path):
    args = list(bench_inference.QUICK_ARGS)
    args[args.index("--data-root") + 1] = str(tmp_path / "data")
    bench_inference.main([*args, "--objects", "1", "3", "--devices", "cpu"])
    rows = _rows(results_dir / "inference.json")
    assert [(r["experiment"], r["model"], r["objects per call"]) for r in rows] == [
        ("nocs_points", "PointNocs", 1),
        ("nocs_points", "PointNocs", 3),
    ]
    assert all(math.isfinite(r["ms per object"]) and r["ms per object"] > 0 for r in rows)
    assert rows[0]["parameters"] > 10_000
