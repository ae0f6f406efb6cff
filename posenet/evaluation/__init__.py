"""posenet.evaluation: trained models and results files scored by the benchmarks' numbers.

- :mod:`~posenet.evaluation.run`: one evaluation, the body of ``python eval.py``, and the
  Python API (:func:`evaluate_checkpoint`, :func:`score_results_file`).
- :mod:`~posenet.evaluation.pipeline`: a model over a dataset's images, one estimate per target
  (or per detection).
- :mod:`~posenet.evaluation.detections`: a BOP detections file as the source of the crops
  (``eval.py detections=<file>``), checked against the checkpoint's classes.
- :mod:`~posenet.evaluation.results_files`: estimates to and from BOP CSV and NOCS JSON files,
  and the published NOCS results pickles (with their own ground truths).
- :mod:`~posenet.evaluation.scoring`: targets, association, ADD(-S), BOP and NOCS numbers.
- :mod:`~posenet.evaluation.grasp_scoring`: grasp success under the estimated poses.
- :mod:`~posenet.evaluation.report`: metrics.json, metrics.md, plots and qualitative images.
"""

from posenet.evaluation.run import (
    EvaluationResult,
    eval_config,
    evaluate,
    evaluate_checkpoint,
    score_results_file,
)

__all__ = [
    "EvaluationResult",
    "eval_config",
    "evaluate",
    "evaluate_checkpoint",
    "score_results_file",
]
