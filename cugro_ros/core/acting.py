"""SfBC action selection (Chen et al. 2023, Sec. 4.3; CuGRO acting on task k).

For a normalised state s on task k:
  1. draw M candidate actions a_1..a_M ~ mu_phi(a | s)           (one batched sampling pass)
  2. score them with the critic head of task k:  Q_m = Q^k(s, a_m)
  3. weights w = softmax(alpha * Q)                                (alpha = 100)
  4. draw `num_selected` candidates without replacement by w and average them (4; 1 for manipulation)
  deterministic mode: a = argmax_m Q_m.

Step 4 is done by Gumbel-top-k: the indices of the k largest alpha Q_m + G_m, G_m ~ Gumbel(0, 1), are
distributed exactly as k successive draws without replacement with probabilities w (Kool et al. 2019),
and it batches over states. (The reference caps alpha Q at the k-th largest + 40 before np.random.choice
only to keep k probabilities non-zero; Gumbel-top-k needs no cap, so none is applied.)

Everything is in the normalised spaces: `q_fn(states, actions) -> (N,)` receives normalised states and
normalised candidate actions (wrap it to denormalise if the critic was trained on raw values), and the
returned actions are normalised: denormalise them with the task's action normaliser before acting.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from torch import Tensor

from cugro_ros.core.diffusion.models import BehaviorModel
from cugro_ros.core.diffusion.samplers import DEFAULT_SOLVER, DEFAULT_STEPS, Solver

QFn = Callable[[Tensor, Tensor], Tensor]



def choose(q: Tensor, candidates: Tensor, alpha: float = 100.0, num_selected: int = 4, deterministic: bool = False,
           generator: torch.Generator | None = None) -> Tensor:
    """The SfBC choice from scored candidates: q (B, M), candidates (B, M, action_dim) -> (B, action_dim)."""
    if q.ndim != 2 or candidates.ndim != 3 or candidates.shape[:2] != q.shape:
        raise ValueError(f"choose: q (B, M) and candidates (B, M, A) expected, got {tuple(q.shape)}, "
                         f"{tuple(candidates.shape)}")
    b, m = q.shape
    if deterministic:
        idx = q.argmax(dim=1)
        return candidates[torch.arange(b, device=q.device), idx]
    if not 1 <= num_selected <= m:
        raise ValueError(f"choose: num_selected must be in [1, {m}] (the number of candidates), got {num_selected}")
    logits = alpha * q.to(torch.float64)
    u = torch.rand(logits.shape, generator=generator, dtype=torch.float64, device=q.device)
    gumbel = -torch.log(-torch.log(u.clamp_(min=1e-300)))
    idx = (logits + gumbel).topk(num_selected, dim=1).indices                       # (B, k) without replacement
    chosen = torch.gather(candidates, 1, idx[:, :, None].expand(-1, -1, candidates.shape[2]))
    return chosen.mean(dim=1)                                                       # average of the k picks


def select_actions(
    behavior: BehaviorModel,
    q_fn: QFn,
    states_norm: Tensor,
    num_candidates: int = 32,
    alpha: float = 100.0,
    num_selected: int = 4,
    deterministic: bool = False,
    steps: int = DEFAULT_STEPS,
    solver: str | Solver = DEFAULT_SOLVER,
    generator: torch.Generator | None = None,
    task_ids: Tensor | int | None = None,
    shared_candidates: int = 0,
) -> Tensor:
    """Batched SfBC acting: B states (B, state_dim) -> (B, action_dim), B*M candidates in one sampling pass.

    `behavior`: where the candidates come from: a diffusion `BehaviorModel` (the ODE with `solver` and
    `steps`) or anything with its `state_dim` and `sample(...)` signature (core/cugro/one_pass.py: one
    forward pass, `solver` and `steps` unused).

    `task_ids`: the task condition of a task-conditioned behavior model (mu(a | s, k)); None otherwise.
    `shared_candidates` (ours): how many of the M candidates come from such a model's shared mu(a | s) (the
    one-hot zeroed; `BehaviorModel.sample`'s `shared_per_state`); the critic head chooses among all M."""
    if states_norm.ndim != 2 or states_norm.shape[1] != behavior.state_dim:
        raise ValueError(f"select_actions: states must be (B, {behavior.state_dim}), got {tuple(states_norm.shape)}")
    if num_candidates < 1:
        raise ValueError(f"select_actions: num_candidates must be >= 1, got {num_candidates}")
    if not deterministic and not 1 <= num_selected <= num_candidates:
        raise ValueError(f"select_actions: num_selected must be in [1, num_candidates={num_candidates}], "
                         f"got {num_selected}")
    b = states_norm.shape[0]
    shared = {"shared_per_state": shared_candidates} if shared_candidates else {}   # a one-pass model has none
    with torch.no_grad():
        cand = behavior.sample(states_norm, steps=steps, solver=solver, generator=generator,
                               num_per_state=num_candidates, task_ids=task_ids, **shared)     # (B*M, A)
        rep_states = states_norm.repeat_interleave(num_candidates, dim=0) if b > 1 else \
            states_norm.expand(num_candidates, -1)
        q = q_fn(rep_states, cand).reshape(b, num_candidates)                       # Q^k(s, a_m)
        return choose(q, cand.reshape(b, num_candidates, -1), alpha, num_selected, deterministic, generator)


def select_action(behavior: BehaviorModel, q_fn: QFn, state_norm: Tensor, **options: Any) -> Tensor:
    """One SfBC decision: a normalised state (state_dim,) -> a normalised action (action_dim,).
    `options` are select_actions' keyword arguments."""
    if state_norm.ndim != 1:
        raise ValueError(f"select_action: state must be 1-D (state_dim,), got {tuple(state_norm.shape)}; "
                         "use select_actions for a batch")
    return select_actions(behavior, q_fn, state_norm[None], **options)[0]
