"""Evaluate a trained posenet model, or score a predictions file, by the benchmarks' numbers.

    python eval.py ckpt_path=outputs/coords/<run>/checkpoints/last.ckpt [refine=icp|none]
    python eval.py ckpt_path=... grasp=true                       # grasp success under the poses
    python eval.py ckpt_path=... fitting=pnp refine=none          # DenseCoords from RGB only
    python eval.py ckpt_path=... detections=dets.json             # crops from BOP detections
    python eval.py predictions=results.csv data.root=data/instance  # BOP CSV, instance level
    python eval.py predictions=results.json data.root=data/nocs     # NOCS JSON, category level
    python eval.py predictions=results_real_test/                   # NOCS results pickles

The options are those of configs/eval.yaml; the work is :func:`posenet.evaluation.evaluate`
(from Python: :func:`posenet.evaluation.evaluate_checkpoint`,
:func:`posenet.evaluation.score_results_file`).
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig


@hydra.main(config_path="configs", config_name="eval", version_base="1.3")
def main(cfg: DictConfig) -> None:
    """Hydra entry point: evaluate, print the tables and where the files went."""
    from posenet.evaluation import evaluate

    try:
        evaluate(cfg)
    except ValueError as error:
        from posenet.run_files import exit_refused

        exit_refused("eval.py", error)


if __name__ == "__main__":
    from posenet.run_files import register_run_name_resolver

    # Before Hydra names the run directory: configs/hydra/default.yaml uses ${pid:}.
    register_run_name_resolver()
    main()
