"""The replay phase of Algorithm 1 (and the reference's relabel step), called by the learner
(learner.py) on its state: pseudo states of the old tasks from the frozen state model (or noise, or the
real old data for oracle), pseudo actions from the frozen behavior model, and labels from the frozen
critic."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch

from cugro_ros.core.cugro.critic import MultiHeadCritic
from cugro_ros.core.cugro.distributed import sample_actions, sample_states
from cugro_ros.core.cugro.errors import LearnerError
from cugro_ros.core.cugro.learner_state import LearnerState, to_numpy
from cugro_ros.core.cugro.records import PolicyFrame, TaskProgress
from cugro_ros.core.data import Dataset


def generate_replay(learner: LearnerState, real_count: int, position: int, old: list[Dataset] | None,
                    stats: dict[str, Any]) -> dict[str, np.ndarray]:
    """Replay data for old tasks 0..position-1, raw (denormalised) states/actions plus labels."""
    m = learner.method
    if not m.replays:
        return {}
    if m.state_source == "real":
        return real_replay(learner, old, range(position))
    if m.needs_state_model and learner.state_model_tasks < position:
        raise LearnerError(f"the state model was trained on {learner.state_model_tasks} task(s) but task "
                           f"{position - 1} must be replayed (was state.train_on_final_task false?)")
    n = max(1, round(learner.config.replay.pseudo_ratio * real_count))
    gen = learner._generator(position, "replay")
    states, actions, heads = [], [], []
    start = time.perf_counter()
    bar = learner.log.bar(n * position, f"[{m.name} task {position}] pseudo samples")
    with bar, learner._precision("generation"):
        for k in range(position):
            s_raw = _pseudo_states(learner, k, n, gen, bar)
            a_raw = _pseudo_actions(learner, s_raw, k, learner.frame, gen)
            states.append(s_raw)
            actions.append(a_raw)
            heads.append(np.full(n, k, dtype=np.int64))
    seconds = time.perf_counter() - start
    replay = {"states": np.concatenate(states), "actions": np.concatenate(actions), "heads": np.concatenate(heads)}
    stats.update(pseudo_samples=int(n * position), pseudo_per_task=int(n),
                 pseudo_per_s=round(n * position / seconds, 1) if seconds > 0 else None)
    if m.labels_from_old_critic:
        with learner._precision("relabel"):
            replay["labels"] = _q_labels(learner, replay, learner.critic, learner.frame)
    return replay


def real_replay(learner: LearnerState, datasets: list[Dataset], tasks) -> dict[str, np.ndarray]:
    """Oracle/multitask: the real old data, labelled with each task's real normalised MC returns."""
    states, actions, heads, labels = [], [], [], []
    for k, d in zip(tasks, datasets, strict=True):
        states.append(d.obs)
        actions.append(d.actions)
        heads.append(np.full(len(d), k, dtype=np.int64))
        labels.append(learner.mc_targets(d, k))
    return {"states": np.concatenate(states), "actions": np.concatenate(actions),
            "heads": np.concatenate(heads), "labels": np.concatenate(labels)}


def _pseudo_states(learner: LearnerState, task: int, n: int, gen: torch.Generator, bar) -> np.ndarray:
    """n raw states of old task `task`: p(s | k) (or noise) in task k's box, denormalised."""
    c = learner.config.replay
    out = []
    for start in range(0, n, c.batch_size):
        count = min(c.batch_size, n - start)
        if learner.method.state_source == "generated":
            with torch.no_grad():   # split across ranks under torchrun, the same rows on every rank
                s_norm = sample_states(learner.dist, learner.state_model, task, count, c.steps, c.solver, gen)
        else:  # noise: N(0, noise_std^2) in the normalised box, clipped to [-1, 1]
            s_norm = torch.randn(count, learner.state_dim, generator=gen, device=learner.device)
            s_norm = (s_norm * c.noise_std).clamp_(-1.0, 1.0)
        out.append(learner.records[task].state_norm.denormalize(to_numpy(s_norm)))
        bar.update(count)
    return np.concatenate(out)


def _pseudo_actions(learner: LearnerState, s_raw: np.ndarray, task: int, frame: PolicyFrame,
                    gen: torch.Generator) -> np.ndarray:
    """a_hat ~ mu(a | s_hat) for raw states, in and out of the behavior model's `frame`."""
    c = learner.config.replay
    s_norm = frame.state_norm(task).normalize(s_raw)
    out = []
    with torch.no_grad():
        for start in range(0, len(s_norm), c.batch_size):
            a = sample_actions(learner.dist, learner.behavior, learner._tensor(s_norm[start:start + c.batch_size]),
                               c.steps, c.solver, gen, learner._behavior_task(task))
            out.append(frame.action_norm(task).denormalize(to_numpy(a)))
    return np.concatenate(out)


def _q_labels(learner: LearnerState, replay: dict[str, np.ndarray], critic: MultiHeadCritic,
              frame: PolicyFrame) -> np.ndarray:
    """Q_old^k(s_hat, a_hat) for every pseudo row (head = its old task), in the critic's `frame`."""
    s, a = frame.normalize(replay["states"], replay["actions"], replay["heads"])
    out = []
    with torch.no_grad():
        for start in range(0, len(s), 65536):
            sl = slice(start, start + 65536)
            q = critic(learner._tensor(s[sl]), learner._tensor(a[sl]),
                       learner._tensor(replay["heads"][sl], np.int64))
            out.append(to_numpy(q))
    return np.concatenate(out)


def relabel(learner: LearnerState, progress: TaskProgress, stats: dict[str, Any]) -> None:
    """Reference step: pseudo actions from the NEW behavior model, labels from the OLD critic."""
    replay = progress.replay
    gen = learner._generator(progress.position, "relabel")
    start = time.perf_counter()
    actions = np.empty_like(replay["actions"])
    with learner._precision("relabel"):
        for k in np.unique(replay["heads"]):
            rows = replay["heads"] == k
            actions[rows] = _pseudo_actions(learner, replay["states"][rows], int(k), learner.frame, gen)
    replay["actions"] = actions
    seconds = time.perf_counter() - start
    stats.update(pseudo_samples=int(len(actions)),
                 pseudo_per_s=round(len(actions) / seconds, 1) if seconds > 0 else None)
    # The critic has not been trained on task K yet: it is still the frozen old critic, in the old frame.
    old_frame = PolicyFrame.from_dict(progress.old_frame, learner.records)
    with learner._precision("relabel"):
        replay["labels"] = _q_labels(learner, replay, learner.critic, old_frame)
