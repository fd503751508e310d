"""Evaluating continual learners: episodes on every learned task, the continual-learning metrics, reports.

- `episodes`: fixed-seed episodes of a policy on one task, all episodes stepped together with
  batched acting (`run_episodes`), and a policy on every task it knows (`evaluate_policy`; a CuGRO
  checkpoint: core/cugro/evaluation.py).
- `metrics`: normalised scores and the matrix metrics (final average, forgetting, backward transfer).
- `report`: the results JSON (docs/results-schema.md), PNG plots and the printed table.
"""

from cugro_ros.core.evaluation.episodes import evaluate_policy, run_episodes
from cugro_ros.core.evaluation.metrics import continual_metrics, normalized_score

__all__ = ["continual_metrics", "evaluate_policy", "normalized_score", "run_episodes"]
