"""benchmarks.record_run: an eval.py output or an ablation summary kept as a results record."""

from __future__ import annotations

import json

import pytest

from benchmarks.publish import render_section
from benchmarks.record_run import build_record, main, markdown_body

_METRICS_MD = """# Evaluation (instance level)

- source: checkpoint outputs/coords/run/checkpoints/last.ckpt
- split: test

Targets: 3, estimated: 2.

| metric | value |
|---|---|
| ADD(-S)@0.1d | 66.7% |
"""


def _eval_run(folder):
    folder.mkdir()
    (folder / "metrics.md").write_text(_METRICS_MD)
    metrics = {
        "level": "instance",
        "settings": {"split": "test"},
        "summary": {"add_s_0.1d": 2 / 3},
        "per_object": {"1": {"add_s_0.1d": 0.5}},
        "timing": {"images": 1},
        "files": ["metrics.json"],
    }
    (folder / "metrics.json").write_text(json.dumps(metrics))
    return folder


def test_markdown_body_drops_the_title_and_the_settings_list():
    assert markdown_body(_METRICS_MD).splitlines() == [
        "Targets: 3, estimated: 2.",
        "",
        "| metric | value |",
        "|---|---|",
        "| ADD(-S)@0.1d | 66.7% |",
    ]
    assert markdown_body("# only a title\n\n- a: 1\n") == ""


def test_an_evaluation_record_keeps_the_table_the_figures_and_how_they_were_made(tmp_path):
    run = _eval_run(tmp_path / "run")
    record = build_record(
        run,
        "coords",
        "a title",
        "python eval.py",
        notes="quiet",
        wall_seconds={"eval": 12.0},
        commit="abc1234",
    )
    assert record["table"].startswith("Targets: 3, estimated: 2.")
    assert "- split: test" not in record["table"]
    assert record["summary"] == {"add_s_0.1d": 2 / 3}
    assert record["per_object"] == {"1": {"add_s_0.1d": 0.5}}
    assert "settings" not in record and "files" not in record
    assert (record["commit"], record["wall_seconds"], record["notes"]) == (
        "abc1234",
        {"eval": 12.0},
        "quiet",
    )
    assert record["machine"]["cores"] >= 1
    section = render_section(record)
    assert "| ADD(-S)@0.1d | 66.7% |" in section and "- commit: `abc1234`" in section


def test_an_ablation_summary_is_recorded_from_summary_files(tmp_path):
    run = tmp_path / "multirun"
    run.mkdir()
    (run / "summary.md").write_text(
        "# sanity\n\nLoss: chordal.\n\n| representation | mean |\n|---|---|\n| rot6d | 1.0 |\n\n"
        "Runs read (1):\n\n- multirun/0 (rot6d, seed 0)\n"
    )
    rows = [{"representation": "rot6d", "mean": 1.0}]
    (run / "summary.json").write_text(json.dumps({"rows": rows, "runs": ["multirun/0"]}))
    record = build_record(run, "sanity", "t", "c", commit="x")
    assert record["table"].splitlines() == [
        "Loss: chordal.",
        "",
        "| representation | mean |",
        "|---|---|",
        "| rot6d | 1.0 |",
    ]
    assert record["rows"] == rows and "runs" not in record


def test_the_command_line_writes_the_record_and_refuses_bad_input(tmp_path, capsys):
    run = _eval_run(tmp_path / "run")
    out = tmp_path / "records"
    args = [str(run), "--name", "coords", "--title", "t", "--command", "c", "--output", str(out)]
    assert main([*args, "--wall", "train=2790", "eval=160.5", "--commit", "abc"]) == 0
    record = json.loads((out / "coords.json").read_text())
    assert record["wall_seconds"] == {"train": 2790.0, "eval": 160.5}
    assert main([*args, "--wall", "train"]) == 2
    assert "--wall: expected stage=seconds" in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main([str(empty), *args[1:]]) == 2
    assert f"run: {str(empty)!r} holds neither" in capsys.readouterr().err
    (run / "metrics.json").write_text("{not json")
    with pytest.raises(ValueError, match="metrics.json: not valid JSON"):
        build_record(run, "coords", "t", "c")
