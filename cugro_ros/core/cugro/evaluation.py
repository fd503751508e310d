"""A CuGRO checkpoint evaluated on every task it knows: the shared fixed-seed episodes
(core/evaluation/episodes.py) of the policy the checkpoint serves."""

from __future__ import annotations

import os
from typing import Any

from cugro_ros.core.cugro.policy import CuGROPolicy
from cugro_ros.core.evaluation.episodes import evaluate_policy


def evaluate_checkpoint(path: str | os.PathLike, episodes: int | None = None, seed: int | None = None,
                        deterministic: bool | None = None, **acting: Any) -> dict[str, Any]:
    """Load a checkpoint and evaluate it on every task it knows (defaults: the config's `evaluation`)."""
    policy = CuGROPolicy.from_checkpoint(path, **acting)
    ev = policy.learner.config.evaluation
    episodes = ev.episodes if episodes is None else episodes
    seed = ev.seed if seed is None else seed
    deterministic = ev.deterministic if deterministic is None else deterministic
    result = evaluate_policy(policy, episodes, seed, deterministic)
    result.update(checkpoint=str(path), method=policy.learner.method.name, episodes=episodes, seed=seed,
                  deterministic=deterministic, acting=policy.describe()["acting"],
                  specs=[t.to_dict() for t in policy.tasks])
    return result
