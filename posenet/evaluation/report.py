"""The files of an evaluation: metrics.json, metrics.md, plots and qualitative images.

:func:`write_evaluation_report` writes, into an output directory (every file atomically):

- ``metrics.json``: the run's description (source, settings), the summary numbers, per object
  (instance level) or per class (category level), time per image and, when evaluated, grasps;
- ``metrics.md``: the same as markdown tables (also returned, for printing);
- ``error_cdfs.png``: cumulative distributions of the per-target errors (rotation, translation,
  and ADD(-S) / diameter or the scale error), misses included at infinity;
- ``ap_vs_threshold.png``: category level, mAP against the IoU, rotation and translation
  thresholds in both modes; instance level, recall against the ADD(-S), MSSD and MSPD thresholds;
- ``precision_recall.png``: per class precision-recall curves of 3D50, 5deg5cm and 10deg5cm
  (category level, exact mode), or of ADD(-S)@0.1d correctness ranked by score (instance level);
- ``grasp_success_vs_error.png``: with grasp outcomes, grasp success against the pose errors;
- ``qualitative/<image id>.png``: images with ground-truth boxes (green) and estimated boxes
  (red) with the estimated axes (x red, y green, z blue) drawn; the caller draws grasps there too.

Convention:
    Numbers in metrics.json are fractions in [0, 1], degrees, centimetres and milliseconds as
    their names say; tables print percentages. Images are RGB in memory, PNG on disk.
"""

from __future__ import annotations

import io
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from posenet.atomic_io import write_atomic
from posenet.evaluation.grasp_scoring import GraspEvaluation
from posenet.evaluation.scoring import (
    CategoryEvaluation,
    EvaluationImage,
    InstanceEvaluation,
)
from posenet.geometry.boxes import box_corners
from posenet.geometry.camera import project_points
from posenet.inference.estimate import PoseEstimate
from posenet.metrics.bop import MSPD_THRESHOLDS, MSSD_THRESHOLDS

__all__ = [
    "METRICS_FILE",
    "TABLE_FILE",
    "draw_boxes",
    "evaluation_markdown",
    "json_ready",
    "qualitative_boxes",
    "qualitative_image_indices",
    "write_evaluation_report",
    "write_png",
]

METRICS_FILE = "metrics.json"
TABLE_FILE = "metrics.md"
_EDGES = [(k, k | bit) for bit in (4, 2, 1) for k in range(8) if not k & bit]
_GREEN, _RED = (40, 200, 40), (230, 40, 40)
_AXES_COLORS = ((230, 40, 40), (40, 200, 40), (40, 90, 240))
_PR_CRITERIA = ("3D50", "5deg5cm", "10deg5cm")
_SUBPIXEL_BITS = 4


def json_ready(value: Any) -> Any:
    """JSON-safe: numpy scalars and arrays to Python lists and numbers, NaN and inf to None."""
    if isinstance(value, Mapping):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_ready(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_png(path: str | Path, image: np.ndarray) -> Path:
    """Write an RGB uint8 image as PNG, atomically."""
    ok, data = cv2.imencode(".png", np.ascontiguousarray(np.asarray(image)[..., ::-1]))
    if not ok:
        raise ValueError(f"image: cannot encode a PNG for {path}")
    return write_atomic(path, data.tobytes())


def _percent(value: float | None) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{100.0 * value:.1f}"


def _number(value: float | None, digits: int = 2) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] * len(header)) + "|"]
    return lines + ["| " + " | ".join(row) + " |" for row in rows]


def _timing_lines(timing: Mapping[str, Any] | None) -> list[str]:
    if not timing:
        return []
    rows = [[name, _number(value, 1)] for name, value in timing.get("ms_per_image", {}).items()]
    lines = [
        "",
        f"## Time per image ({timing.get('images', 0)} images, "
        f"{timing.get('device', 'unknown device')})",
        "",
    ]
    return lines + _table(["stage", "ms"], rows)


def _grasp_lines(grasp: Mapping[str, Any] | None) -> list[str]:
    if not grasp:
        return []
    mus = grasp["mu"]
    rows = [
        [f"{mu:g}", _percent(rate), _percent(p1), _percent(pk), _percent(cleared)]
        for mu, rate, p1, pk, cleared in zip(
            mus,
            grasp["success_rate"],
            grasp["precision_at_1"],
            grasp["precision_at_k"],
            grasp["percent_cleared"],
        )
    ]
    lines = [
        "",
        f"## Grasps under the estimated poses (top {grasp['top_k']} per object, {grasp['objects']} "
        "objects)",
        "",
    ]
    lines += _table(
        ["mu", "success rate %", "Precision@1 %", f"Precision@{grasp['top_k']} %", "cleared %"],
        rows,
    )
    planning = grasp.get("planning_ms_per_image")
    if planning is not None:
        lines += [
            "",
            f"Planning time, image to camera-frame grasps: {_number(planning, 1)} ms per image.",
        ]
    return lines


def evaluation_markdown(payload: Mapping[str, Any]) -> str:
    """The markdown tables of a metrics.json payload (see :func:`write_evaluation_report`)."""
    source = payload["source"]
    lines = [f"# Evaluation ({payload['level']} level)", "", f"- source: {source}"]
    for key, value in payload.get("settings", {}).items():
        if not isinstance(value, Mapping):
            lines.append(f"- {key}: {value}")
    summary = payload["summary"]
    lines += ["", f"Targets: {summary['targets']}, estimated: {summary['estimated']}.", ""]
    if payload["level"] == "instance":
        rows = [
            ["ADD(-S)@0.1d %", _percent(summary["add_s_0.1d"])],
            ["ADD(-S) AUC (0-10 cm) %", _percent(summary["add_s_auc"])],
            ["5deg5cm %", _percent(summary["5deg5cm"])],
            ["10deg10cm %", _percent(summary["10deg10cm"])],
            ["AR_MSSD %", _percent(summary["ar_mssd"])],
            ["AR_MSPD %", _percent(summary["ar_mspd"])],
            ["AR (MSSD, MSPD; no VSD) %", _percent(summary["ar_mssd_mspd"])],
            *(
                [
                    ["AR_VSD %", _percent(summary["ar_vsd"])],
                    ["AR (VSD, MSSD, MSPD; BOP) %", _percent(summary["ar"])],
                ]
                if "ar_vsd" in summary
                else []
            ),
            [
                "mean / median rotation error (deg)",
                f"{_number(summary['mean_rotation_error_deg'])} / "
                f"{_number(summary['median_rotation_error_deg'])}",
            ],
            [
                "mean / median translation error (cm)",
                f"{_number(summary['mean_translation_error_cm'])} / "
                f"{_number(summary['median_translation_error_cm'])}",
            ],
        ]
        lines += _table(["metric", "value"], rows)
        lines += ["", "## Per object", ""]
        per_object = [
            [
                name,
                str(v["targets"]),
                _percent(v["add_s_0.1d"]),
                _percent(v["5deg5cm"]),
                _percent(v["ar_mssd"]),
                _percent(v["ar_mspd"]),
            ]
            for name, v in payload["per_object"].items()
        ]
        lines += _table(
            ["object", "targets", "ADD(-S)@0.1d %", "5deg5cm %", "AR_MSSD %", "AR_MSPD %"],
            per_object,
        )
    else:
        exact, legacy = summary["exact"], summary["legacy"]
        rows = [[name, _percent(exact[name]), _percent(legacy[name])] for name in exact]
        lines += [
            "NOCS mAP in % (exact: exact oriented IoU, misses count; legacy: the original code's "
            "IoU and matched-only pose AP).",
            "",
        ]
        lines += _table(["criterion", "mAP exact", "mAP legacy"], rows)
        lines += ["", "## Per class (exact mode)", ""]
        names = list(exact)
        per_class = [
            [name, str(payload["num_ground_truths"].get(name, 0))]
            + [_percent(values[m]) for m in names]
            for name, values in payload["per_class"].items()
        ]
        lines += _table(["class", "targets"] + names, per_class)
        lines += [
            "",
            f"Mean rotation error {_number(summary['mean_rotation_error_deg'])} deg, translation "
            "error "
            f"{_number(summary['mean_translation_error_cm'])} cm, relative scale error "
            f"{_number(summary['mean_scale_error'], 3)} (estimated targets).",
        ]
    lines += _timing_lines(payload.get("timing"))
    lines += _grasp_lines(payload.get("grasp"))
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------- plots
def _figure_bytes(figure) -> bytes:
    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    figure.tight_layout()
    figure.savefig(buffer, format="png", dpi=110)
    plt.close(figure)
    return buffer.getvalue()


def _cdf(axis, values: np.ndarray, label: str, xlabel: str) -> None:
    finite = np.sort(values[np.isfinite(values)])
    total = max(1, values.size)
    if finite.size:
        axis.step(finite, np.arange(1, finite.size + 1) / total, where="post", label=label)
    axis.set_xlabel(xlabel)
    axis.set_ylabel("share of targets")
    axis.set_ylim(0.0, 1.0)
    axis.grid(alpha=0.3)


def _subplots(count: int):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, count, figsize=(4.2 * count, 3.6))
    return figure, np.atleast_1d(axes)


def _instance_plots(evaluation: InstanceEvaluation) -> dict[str, bytes]:
    figure, axes = _subplots(3)
    _cdf(axes[0], np.degrees(evaluation.rotation_error), "rotation", "rotation error (deg)")
    _cdf(axes[1], 100.0 * evaluation.translation_error, "translation", "translation error (cm)")
    _cdf(axes[2], evaluation.add_s_error / evaluation.diameters, "ADD(-S)", "ADD(-S) / diameter")
    axes[2].axvline(0.1, color="grey", linestyle="--", linewidth=1)
    plots = {"error_cdfs.png": _figure_bytes(figure)}

    figure, axes = _subplots(3)
    fractions = np.linspace(0.0, 0.5, 101)
    relative = evaluation.add_s_error / evaluation.diameters
    axes[0].plot(fractions, [(relative < f).mean() for f in fractions])
    axes[0].set_xlabel("ADD(-S) threshold / diameter")
    mssd_thresholds = np.asarray(MSSD_THRESHOLDS)
    axes[1].plot(
        mssd_thresholds,
        [(evaluation.mssd_error < f * evaluation.diameters).mean() for f in mssd_thresholds],
        marker="o",
    )
    axes[1].set_xlabel("MSSD threshold / diameter")
    mspd_thresholds = np.asarray(MSPD_THRESHOLDS)
    axes[2].plot(
        mspd_thresholds, [(evaluation.mspd_error < f).mean() for f in mspd_thresholds], marker="o"
    )
    axes[2].set_xlabel("MSPD threshold (px at 640 px width)")
    for axis in axes:
        axis.set_ylabel("recall")
        axis.set_ylim(0.0, 1.02)
        axis.grid(alpha=0.3)
    plots["ap_vs_threshold.png"] = _figure_bytes(figure)

    figure, axes = _subplots(1)
    precision, recall, ap = evaluation.precision_recall()
    if precision.size:
        axes[0].plot(recall, precision, label=f"ADD(-S)@0.1d, AP {100 * ap:.1f}")
        axes[0].legend()
    axes[0].set_xlabel("recall")
    axes[0].set_ylabel("precision")
    axes[0].set_xlim(0.0, 1.0)
    axes[0].set_ylim(0.0, 1.02)
    axes[0].grid(alpha=0.3)
    plots["precision_recall.png"] = _figure_bytes(figure)
    return plots


def _category_plots(evaluation: CategoryEvaluation) -> dict[str, bytes]:
    figure, axes = _subplots(3)
    _cdf(axes[0], np.degrees(evaluation.rotation_error), "rotation", "rotation error (deg)")
    _cdf(axes[1], 100.0 * evaluation.translation_error, "translation", "box centre error (cm)")
    _cdf(axes[2], evaluation.scale_error, "scale", "relative scale error")
    plots = {"error_cdfs.png": _figure_bytes(figure)}

    figure, axes = _subplots(3)
    for result, style in ((evaluation.exact, "-"), (evaluation.legacy, "--")):
        for axis, sweep, label in (
            (axes[0], result.iou_sweep, "3D IoU threshold"),
            (axes[1], result.rotation_sweep, "rotation threshold (deg)"),
            (axes[2], result.translation_sweep, "translation threshold (cm)"),
        ):
            if sweep is not None:
                axis.plot(sweep.thresholds, sweep.mean, style, label=result.mode)
            axis.set_xlabel(label)
    for axis in axes:
        axis.set_ylabel("mAP")
        axis.set_ylim(0.0, 1.02)
        axis.grid(alpha=0.3)
        axis.legend()
    plots["ap_vs_threshold.png"] = _figure_bytes(figure)

    figure, axes = _subplots(len(_PR_CRITERIA))
    for axis, criterion in zip(axes, _PR_CRITERIA):
        for name, curve in evaluation.exact.pr_curves.get(criterion, {}).items():
            if curve.recall.size and np.isfinite(curve.recall).all():
                axis.plot(curve.recall, curve.precision, label=name)
        axis.set_title(criterion)
        axis.set_xlabel("recall")
        axis.set_ylabel("precision")
        axis.set_xlim(0.0, 1.0)
        axis.set_ylim(0.0, 1.02)
        axis.grid(alpha=0.3)
        if axis.get_lines():
            axis.legend(fontsize=7)
    plots["precision_recall.png"] = _figure_bytes(figure)
    return plots


def _grasp_plot(grasps: GraspEvaluation) -> bytes:
    figure, axes = _subplots(3)
    labels = {
        "rotation_deg": "rotation error (deg)",
        "translation_cm": "translation error (cm)",
        "add_s_cm": "ADD(-S) (cm)",
    }
    columns = sorted({int(np.argmin(np.abs(grasps.mu_grid - mu))) for mu in (0.4, 0.8, 1.2)})
    for axis, (name, (errors, edges)) in zip(axes, grasps.error_bins().items()):
        rates, counts = grasps.success_by_error(errors, edges)
        centres = np.arange(len(edges) - 1)
        for m in columns:
            axis.plot(centres, rates[:, m], marker="o", label=f"mu {grasps.mu_grid[m]:g}")
        axis.set_xticks(
            centres,
            [f"{a:g}-{b:g}" for a, b in zip(edges[:-1], edges[1:])],
            rotation=45,
            fontsize=7,
        )
        axis.set_xlabel(labels[name])
        axis.set_ylabel("grasp success")
        axis.set_ylim(0.0, 1.02)
        axis.grid(alpha=0.3)
        axis.legend(fontsize=7)
    return _figure_bytes(figure)


# ------------------------------------------------------------------------------- qualitative
def _fixed_point(pixel: np.ndarray) -> tuple[int, int]:
    # cv2 draws sub-pixel end points given in fixed point; clipping keeps them inside int32.
    x, y = np.round(np.clip(pixel, -1e5, 1e5) * (1 << _SUBPIXEL_BITS))
    return int(x), int(y)


def _line(
    image: np.ndarray,
    start: np.ndarray,
    end: np.ndarray,
    color: tuple[int, int, int],
    thickness: int,
) -> None:
    if not (np.all(np.isfinite(start)) and np.all(np.isfinite(end))):
        return
    cv2.line(
        image, _fixed_point(start), _fixed_point(end), color, thickness, cv2.LINE_AA, _SUBPIXEL_BITS
    )


def draw_boxes(
    image: np.ndarray,
    K: np.ndarray,
    poses: Sequence[np.ndarray],
    sizes: Sequence[np.ndarray],
    color: tuple[int, int, int],
    axes: bool = False,
    thickness: int = 2,
) -> np.ndarray:
    """Draw oriented 3D boxes (and optionally their axes) on a copy of an RGB image.

    Args:
        image: (H, W, 3) uint8.
        K: intrinsics, (3, 3).
        poses: box poses, each (4, 4), box centre at the pose origin.
        sizes: box side lengths, each (3,), metres.
        color: RGB line colour.
        axes: also draw the box axes (x red, y green, z blue), half a side long.
        thickness: line width, pixels.

    Returns:
        the drawn image; boxes with a corner behind the camera are skipped.
    """
    canvas = np.ascontiguousarray(np.asarray(image, dtype=np.uint8).copy())
    for pose, size in zip(poses, sizes):
        pose, size = np.asarray(pose, dtype=np.float64), np.asarray(size, dtype=np.float64)
        corners = box_corners(size, pose)
        if not np.all(np.isfinite(corners)) or np.any(corners[:, 2] <= 0):
            continue
        pixels = np.asarray(project_points(corners, K))
        for a, b in _EDGES:
            _line(canvas, pixels[a], pixels[b], color, thickness)
        if axes:
            ends = pose[:3, 3] + 0.5 * (pose[:3, :3] * size).T
            if np.any(ends[:, 2] <= 0):
                continue
            origin = np.asarray(project_points(pose[None, :3, 3], K))[0]
            for end, axis_color in zip(np.asarray(project_points(ends, K)), _AXES_COLORS):
                _line(canvas, origin, end, axis_color, thickness)
    return canvas


def qualitative_image_indices(count: int, num_images: int) -> list[int]:
    """``count`` image positions spread evenly over ``num_images`` (deterministic)."""
    if count <= 0 or num_images <= 0:
        return []
    return sorted({int(i) for i in np.linspace(0, num_images - 1, min(count, num_images)).round()})


def _box_pose(R: np.ndarray, center: np.ndarray) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = R, center
    return pose


def qualitative_boxes(
    image: EvaluationImage,
    estimates: Sequence[PoseEstimate],
    level: str,
    models: Mapping[int, Any] | None = None,
) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """Ground-truth and estimated box poses and sizes of one image.

    Instance level draws each model's bounding box (``models`` gives centre and extents); category
    level the NOCS boxes (estimated size at the box centre).

    Returns:
        ``(gt_poses, gt_sizes, estimated_poses, estimated_sizes)``.
    """
    gt_poses = [_box_pose(t.R, t.box_center) for t in image.targets]
    gt_sizes = [t.extents for t in image.targets]
    est_poses, est_sizes = [], []
    for estimate in estimates:
        if not estimate.success:
            continue
        if level == "instance":
            model = (models or {}).get(estimate.key)
            if model is None:
                continue
            est_poses.append(_box_pose(estimate.R, estimate.R @ model.center + estimate.t))
            est_sizes.append(model.extents)
        else:
            est_poses.append(_box_pose(estimate.R, estimate.t))
            est_sizes.append(estimate.size)
    return gt_poses, gt_sizes, est_poses, est_sizes


def write_evaluation_report(
    output_dir: str | Path,
    payload: Mapping[str, Any],
    evaluation: InstanceEvaluation | CategoryEvaluation,
    qualitative: Mapping[str, np.ndarray] | None = None,
    grasps: GraspEvaluation | None = None,
) -> tuple[dict[str, Path], str]:
    """Write metrics.json, metrics.md, the plots and the qualitative images.

    Args:
        output_dir: the evaluation's directory (created).
        payload: the metrics.json content: ``level`` ("instance" or "category"), ``source``,
            ``settings``, ``summary``, ``per_object`` or ``per_class`` (+ ``num_ground_truths``),
            and optionally ``timing`` and ``grasp``.
        evaluation: the scores the plots are drawn from.
        qualitative: image id -> drawn RGB image, written to ``qualitative/<image id>.png``.
        grasps: grasp outcomes, plotted as ``grasp_success_vs_error.png`` (success against the
            rotation error, translation error and ADD(-S), binned, at mu = 0.4, 0.8 and 1.2).

    Returns:
        ``(files, table)``: name -> path of every file written, and the markdown table.
    """
    out = Path(output_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}
    plots = (
        _instance_plots(evaluation)
        if isinstance(evaluation, InstanceEvaluation)
        else _category_plots(evaluation)
    )
    if grasps is not None:
        plots["grasp_success_vs_error.png"] = _grasp_plot(grasps)
    for name, data in plots.items():
        files[name] = write_atomic(out / name, data)
    for image_id, picture in (qualitative or {}).items():
        files[f"qualitative/{image_id}.png"] = write_png(
            out / "qualitative" / f"{image_id}.png", picture
        )
    table = evaluation_markdown(payload)
    files[TABLE_FILE] = write_atomic(out / TABLE_FILE, table)
    full = dict(payload)
    full["files"] = sorted([*files, METRICS_FILE])
    files[METRICS_FILE] = write_atomic(
        out / METRICS_FILE, json.dumps(json_ready(full), indent=2, allow_nan=False) + "\n"
    )
    return files, table
