"""Network inference time per object of each pose model, on the crops of one image and on a
larger batch.

    python -m benchmarks.bench_inference
        [--experiments nocs nocs_points coords coords_points direct rotation_points]
        [--scenes 40] [--objects 4 32] [--data-root data/bench] [--repeats 5] [--threads 1]
        [--devices cpu cuda]

Each experiment's default model (configs/experiment/*.yaml, untrained: the time does not depend
on the weights) runs in eval mode on validation crops of a small dataset generated under
<data-root>/<experiment>/ on first use. The figure is the median over ``--repeats`` of the
model's own prediction call (``predict`` for the dense and point models, ``predict_pose`` for
PointPose and DirectPose: what the estimator calls before the fit) on ``--objects`` crops at
once, divided by their number. Crop-making, the pose fit and ICP are not included: eval.py's
report times those per image.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from benchmarks.harness import (
    add_run_options,
    milliseconds_per_item,
    torch_devices,
    use_threads,
    write_report,
)

REPO_ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ("nocs", "nocs_points", "coords", "coords_points", "direct", "rotation_points")
QUICK_ARGS = (
    "--experiments",
    "nocs_points",
    "--scenes",
    "4",
    "--objects",
    "2",
    "--repeats",
    "2",
    "--data-root",
    "data/bench/quick",
)
"""Options of the smoke configuration that ``python -m benchmarks.run --quick`` uses."""


def _config(experiment: str, scenes: int, data_root: Path):
    overrides = [
        f"experiment={experiment}",
        f"paths.root_dir={REPO_ROOT}",
        f"data.sources.synthetic.root={data_root / experiment}",
        f"data.sources.synthetic.generate.num_scenes={scenes}",
        "data.num_workers=0",
    ]
    with initialize_config_dir(config_dir=str(REPO_ROOT / "configs"), version_base="1.3"):
        return compose("train", overrides=overrides)


def _crops(cfg, count: int) -> dict[str, torch.Tensor]:
    datamodule = instantiate(cfg.data)
    datamodule.prepare_data()
    datamodule.setup("fit")
    # Validation crops repeated until there are enough: the time does not depend on which.
    items = []
    for batch in datamodule.val_dataloader():
        items.append(batch)
        if sum(b["R"].shape[0] for b in items) >= count:
            break
    merged = {
        key: torch.cat([b[key] for b in items])
        for key, value in items[0].items()
        if isinstance(value, torch.Tensor)
    }
    repeats = -(-count // merged["R"].shape[0])
    return {key: value.repeat_interleave(repeats, dim=0)[:count] for key, value in merged.items()}


def _prediction(model: torch.nn.Module):
    return model.predict_pose if model.pose_kind == "direct" else model.predict


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiments", nargs="+", default=list(EXPERIMENTS), choices=EXPERIMENTS)
    parser.add_argument(
        "--scenes", type=int, default=40, help="scenes of each generated benchmark dataset"
    )
    parser.add_argument(
        "--objects", type=int, nargs="+", default=[4, 32], help="crops per prediction call"
    )
    parser.add_argument(
        "--data-root",
        type=Path,
        default=REPO_ROOT / "data" / "bench",
        help="where the benchmark datasets are generated",
    )
    add_run_options(parser)
    args = parser.parse_args(argv)
    if min(args.objects) < 1:
        parser.error(f"--objects: expected counts >= 1, got {args.objects}")
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    settings = {**vars(args), **use_threads(args.threads)}

    rows = []
    for experiment in args.experiments:
        cfg = _config(experiment, args.scenes, args.data_root.resolve())
        crops = _crops(cfg, max(args.objects))
        for device in torch_devices(args.devices):
            torch.manual_seed(0)
            model = instantiate(cfg.model).to(device).eval()
            predict = _prediction(model)
            parameters = sum(p.numel() for p in model.parameters())
            for count in args.objects:
                batch = {key: value[:count].to(device) for key, value in crops.items()}

                def run(batch=batch, predict=predict) -> None:
                    with torch.no_grad():
                        predict(batch)

                ms = milliseconds_per_item(run, count, args.repeats, device)
                rows.append(
                    [
                        experiment,
                        cfg.model._target_.rsplit(".", 1)[-1],
                        str(device),
                        count,
                        ms,
                        parameters,
                    ]
                )
    write_report(
        "inference",
        ["experiment", "model", "device", "objects per call", "ms per object", "parameters"],
        rows,
        settings=settings,
        notes="the model's prediction call (predict, or predict_pose for direct models) in eval "
        "mode on validation crops, median of --repeats, per object; no crop-making, fit or ICP",
    )


if __name__ == "__main__":
    main()
