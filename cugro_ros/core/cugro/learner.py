"""`CuGROLearner`: Algorithm 1 of the CuGRO appendix, task by task, phase by phase.

`learn_task(D_K)` runs these phases (each can be checkpointed; `on_phase` is called after each):

    replay    K > 1: for each old task k < K draw N = pseudo_ratio * |D_K| pseudo states
              s_hat ~ p(s | k) from the frozen state model (in task k's normalised space,
              denormalised with task k's normaliser), pseudo actions a_hat ~ mu(a | s_hat) from the
              frozen behavior model, and (when the critic is distilled) pseudo labels
              Q_old^k(s_hat, a_hat) from the frozen critic. Then register task K (its normalisers,
              its return statistics). Models are "initialised from the previous task" simply by
              training the same modules further.
    state     train p(s | k) on real states of K (condition K) + pseudo states (condition k).
    behavior  train mu(a | s) on real (s, a) of K + the pseudo pairs, uniform over the union.
              (`behavior.task_conditioned`: mu(a | s, k), each row with its task's one-hot; pseudo
              actions of task k and acting on task k then condition on k. docs/learner.md.)
    relabel   (reference) redraw a_hat with the NEW behavior model and relabel with the old critic.
    critic    (Q^K(s, a) - G_tilde)^2 on D_K  +  lambda * sum_{k<K} mean (Q^k(s_hat, a_hat) - Q_old^k)^2;
              optional SfBC value iterations re-target head K and refit.

Normalisation (see docs/learner.md, "Frames"): the state model always works in per-task min-max
space (it is task-conditioned and generates task k's states in task k's box). The paper's behavior
model is NOT task-conditioned; by default (`normalization.policy_frame: global`) it and the critic see states
and actions normalised with the union of all seen tasks' bounds, which grows when a task with a wider
range arrives. The raw pseudo data is stored, so every consumer normalises it with the frame it was
trained in: the frozen old models with the old frame, the new models with the new one. With
`policy_frame: task` every row is normalised with its own task's normaliser (the reference code).

Every random draw comes from a generator seeded by (config.seed, task position, phase), so a run
resumed at a phase boundary gives the same weights as an uninterrupted one.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from cugro_ros import __version__
from cugro_ros.core.cugro.checkpoint import CheckpointError, load_into, read_arrays, read_manifest, read_weights
from cugro_ros.core.cugro.config import CuGROConfig
from cugro_ros.core.cugro.critic import MultiHeadCritic
from cugro_ros.core.cugro.distributed import DistContext, batch_plan, check_batches, sample_actions, sample_states
from cugro_ros.core.cugro.loops import (
    FitStats,
    IndexSampler,
    ProgressLog,
    fit,
    peak_memory_mb,
    reset_peak_memory,
    steps_for,
)
from cugro_ros.core.cugro.methods import Method, get_method
from cugro_ros.core.cugro.returns import ReturnStats, episode_cuts, monte_carlo_returns, planned_returns
from cugro_ros.core.data import Dataset
from cugro_ros.core.diffusion.models import BehaviorModel, StateModel
from cugro_ros.core.diffusion.schedule import VPSchedule
from cugro_ros.core.finite import ObservationError, check_model_input
from cugro_ros.core.normalize import MinMaxNormalizer
from cugro_ros.core.precision import PrecisionError, check_precision, compute_precision, resolve_precision
from cugro_ros.core.tasks import TaskSpec, make_env

PHASES = ("replay", "state", "behavior", "relabel", "critic")


class LearnerError(ValueError):
    """Inputs to the learner do not fit (dimensions, task order, missing old datasets)."""


def phase_seed(seed: int, position: int, phase: str) -> int:
    digest = hashlib.sha256(f"cugro/{seed}/{position}/{phase}".encode()).digest()
    return int.from_bytes(digest[:8], "little") & ((1 << 63) - 1)


def dataset_fingerprint(dataset: Dataset) -> str:
    h = hashlib.sha256(dataset.spec.to_json().encode())
    for name in ("obs", "actions", "rewards", "terminated", "truncated", "episode"):
        h.update(np.ascontiguousarray(getattr(dataset, name)).tobytes())
    return h.hexdigest()[:16]


def union_normalizer(normalizers: Sequence[MinMaxNormalizer]) -> MinMaxNormalizer:
    """The min-max normaliser over the union of the given boxes."""
    low = np.min(np.stack([n.low for n in normalizers]), axis=0)
    high = np.max(np.stack([n.high for n in normalizers]), axis=0)
    return MinMaxNormalizer(low, high)


# --------------------------------------------------------------------------------------------
# What the learner keeps per task, and the normalisation frames


@dataclass
class TaskRecord:
    spec: TaskSpec
    state_norm: MinMaxNormalizer
    action_norm: MinMaxNormalizer
    returns: ReturnStats
    num_transitions: int
    fingerprint: str
    behavior_return: float
    random_return: float
    action_low: list[float]
    action_high: list[float]

    def to_dict(self) -> dict[str, Any]:
        return {"spec": self.spec.to_dict(), "state_normalizer": self.state_norm.to_dict(),
                "action_normalizer": self.action_norm.to_dict(), "return_stats": self.returns.to_dict(),
                "num_transitions": self.num_transitions, "fingerprint": self.fingerprint,
                "behavior_return": self.behavior_return, "random_return": self.random_return,
                "action_low": self.action_low, "action_high": self.action_high}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TaskRecord:
        return cls(TaskSpec.from_dict(d["spec"]), MinMaxNormalizer.from_dict(d["state_normalizer"]),
                   MinMaxNormalizer.from_dict(d["action_normalizer"]), ReturnStats.from_dict(d["return_stats"]),
                   int(d["num_transitions"]), str(d["fingerprint"]), float(d["behavior_return"]),
                   float(d["random_return"]), list(d["action_low"]), list(d["action_high"]))


@dataclass
class PolicyFrame:
    """How states/actions are normalised for the behavior model and the critic."""

    mode: str                                   # "global" | "task"
    records: list[TaskRecord]
    global_state: MinMaxNormalizer | None = None
    global_action: MinMaxNormalizer | None = None

    def state_norm(self, task: int) -> MinMaxNormalizer:
        return self.global_state if self.mode == "global" else self.records[task].state_norm

    def action_norm(self, task: int) -> MinMaxNormalizer:
        return self.global_action if self.mode == "global" else self.records[task].action_norm

    def refit(self) -> None:
        """Global bounds = union of every registered task's bounds (they only grow)."""
        self.global_state = union_normalizer([r.state_norm for r in self.records])
        self.global_action = union_normalizer([r.action_norm for r in self.records])

    def normalize(self, states: np.ndarray, actions: np.ndarray, tasks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Row-wise normalisation; `tasks[i]` picks the normaliser in the per-task frame."""
        s, a = np.empty_like(states, dtype=np.float64), np.empty_like(actions, dtype=np.float64)
        for k in np.unique(tasks):
            rows = tasks == k
            s[rows] = self.state_norm(int(k)).normalize(states[rows])
            a[rows] = self.action_norm(int(k)).normalize(actions[rows])
        return s, a

    def to_dict(self) -> dict[str, Any]:
        return {"mode": self.mode,
                "global_state": self.global_state.to_dict() if self.global_state else None,
                "global_action": self.global_action.to_dict() if self.global_action else None}

    @classmethod
    def from_dict(cls, d: dict[str, Any], records: list[TaskRecord]) -> PolicyFrame:
        return cls(d["mode"], records,
                   MinMaxNormalizer.from_dict(d["global_state"]) if d.get("global_state") else None,
                   MinMaxNormalizer.from_dict(d["global_action"]) if d.get("global_action") else None)


@dataclass
class TaskProgress:
    """A task in progress: which phases are done, the pseudo data, timings."""

    position: int
    phases_done: list[str] = field(default_factory=list)
    replay: dict[str, np.ndarray] = field(default_factory=dict)
    old_frame: dict[str, Any] | None = None
    phases: dict[str, dict[str, Any]] = field(default_factory=dict)   # per-phase stats (seconds, rates, memory)

    @property
    def complete(self) -> bool:
        return "critic" in self.phases_done

    def to_dict(self) -> dict[str, Any]:
        return {"position": self.position, "phases_done": list(self.phases_done), "old_frame": self.old_frame,
                "phases": self.phases}

    @classmethod
    def from_dict(cls, d: dict[str, Any], replay: dict[str, np.ndarray] | None) -> TaskProgress:
        return cls(int(d["position"]), list(d["phases_done"]), dict(replay or {}), d.get("old_frame"),
                   dict(d.get("phases", {})))


def _action_bounds(spec: TaskSpec) -> tuple[list[float], list[float]]:
    env = make_env(spec)
    try:
        return env.action_space.low.astype(float).tolist(), env.action_space.high.astype(float).tolist()
    finally:
        env.close()


def _numpy(x: torch.Tensor) -> np.ndarray:
    return x.detach().double().cpu().numpy()   # also from a bf16 tensor (numpy has no bf16)


# --------------------------------------------------------------------------------------------
# The learner


class CuGROLearner:
    """The three models, the per-task records and Algorithm 1. One instance per run of a method."""

    def __init__(self, config: CuGROConfig, method: Method | str, log: ProgressLog | None = None):
        self.method = get_method(method) if isinstance(method, str) else method
        self.config = config = self.method.configure(config)
        self.log = log or ProgressLog(enabled=False)
        self.records: list[TaskRecord] = []
        self.frame = PolicyFrame(config.normalization.policy_frame, self.records)
        self.state_dim: int | None = None
        self.action_dim: int | None = None
        self.behavior: BehaviorModel | None = None
        self.state_model: StateModel | None = None
        self.critic: MultiHeadCritic | None = None
        self.state_model_tasks = 0        # tasks the state model has been trained on
        self.history: list[dict[str, Any]] = []   # per learned task: position, spec, per-phase stats
        self.device = torch.device(config.device)
        if self.device.type == "cuda" and not torch.cuda.is_available():
            raise LearnerError(f"config device '{config.device}' but CUDA is not available here")
        if config.torch_threads > 0:
            torch.set_num_threads(config.torch_threads)
        for name, value in dataclasses.asdict(config.precision).items():
            try:
                check_precision(value, self.device, f"precision.{name}")
            except PrecisionError as exc:
                raise LearnerError(str(exc)) from None
        self.dist = DistContext.current()    # this rank under torchrun; world size 1 otherwise
        check_batches(config, self.dist.world_size)

    def _precision(self, phase: str):
        """The compute-precision context of `phase` (a field of config.precision)."""
        return compute_precision(getattr(self.config.precision, phase), self.device)

    @property
    def num_tasks(self) -> int:
        """Tasks registered (the last one may still be in progress)."""
        return len(self.records)

    def _tensor(self, x: np.ndarray, dtype=np.float32) -> torch.Tensor:
        return torch.as_tensor(np.asarray(x, dtype=dtype)).to(self.device)

    # -- models ---------------------------------------------------------------------------------
    def _schedule(self) -> VPSchedule:
        return VPSchedule(self.config.diffusion.beta_min, self.config.diffusion.beta_max)

    def _build_models(self, state_dim: int, action_dim: int, with_state_model: bool) -> None:
        c = self.config
        self.state_dim, self.action_dim = state_dim, action_dim
        self.behavior = BehaviorModel(state_dim, action_dim, c.behavior.net.to_net_config(), self._schedule(),
                                      num_task_slots=c.max_tasks if c.behavior.task_conditioned else 0)
        self.state_model = (StateModel(state_dim, c.max_tasks, c.state.net.to_net_config(), self._schedule())
                            if with_state_model else None)
        self.critic = MultiHeadCritic(state_dim, action_dim, c.critic.hidden_dim, c.critic.num_layers, c.max_tasks)
        for model in (self.behavior, self.state_model, self.critic):
            if model is not None:
                model.to(self.device)

    def _init_models(self, state_dim: int, action_dim: int, position: int) -> None:
        torch.manual_seed(phase_seed(self.config.seed, position, "init"))
        self._build_models(state_dim, action_dim, self.method.needs_state_model)

    # -- registering a task -----------------------------------------------------------------------
    def _make_record(self, dataset: Dataset) -> TaskRecord:
        returns = monte_carlo_returns(dataset.rewards, episode_cuts(dataset.terminated, dataset.truncated,
                                                                    dataset.episode), self.config.critic.gamma)
        low, high = _action_bounds(dataset.spec)
        return TaskRecord(dataset.spec, MinMaxNormalizer().fit(dataset.obs), MinMaxNormalizer().fit(dataset.actions),
                          ReturnStats.fit(returns, self.config.critic.std_floor), len(dataset),
                          dataset_fingerprint(dataset), float(dataset.behavior_return), float(dataset.random_return),
                          low, high)

    def _register(self, dataset: Dataset) -> None:
        if self.num_tasks >= self.config.max_tasks:
            raise LearnerError(f"already learned max_tasks={self.config.max_tasks} tasks; raise config max_tasks")
        self.records.append(self._make_record(dataset))
        self.frame.refit()

    def _check_dataset(self, dataset: Dataset, where: str) -> None:
        if len(dataset) == 0:
            raise LearnerError(f"{where}: dataset of {dataset.spec.describe()} is empty")
        if self.state_dim is not None and (dataset.obs_dim, dataset.act_dim) != (self.state_dim, self.action_dim):
            raise LearnerError(f"{where}: dataset of {dataset.spec.describe()} has obs/action dims "
                               f"{dataset.obs_dim}/{dataset.act_dim}, the learner has "
                               f"{self.state_dim}/{self.action_dim}")
        for name in ("obs", "actions", "rewards", "next_obs"):
            try:
                check_model_input(getattr(dataset, name), f"'{name}'")   # NaN/inf or beyond float32's range
            except ObservationError as exc:
                raise LearnerError(f"{where}: dataset of {dataset.spec.describe()}: {exc}") from None

    def _check_old_datasets(self, old: Sequence[Dataset] | None, count: int) -> list[Dataset]:
        if old is None or len(old) < count:
            raise LearnerError(f"method '{self.method.name}' replays real data: pass the {count} old dataset(s) "
                               f"as old_datasets (got {0 if old is None else len(old)})")
        old = list(old)[:count]
        for k, d in enumerate(old):
            if dataset_fingerprint(d) != self.records[k].fingerprint:
                raise LearnerError(f"old_datasets[{k}] ({d.spec.describe()}) is not the dataset task {k} was "
                                   f"learned from (fingerprint differs)")
        return old

    def mc_targets(self, dataset: Dataset, task: int) -> np.ndarray:
        """Task `task`'s normalised Monte-Carlo targets G_tilde for every row of `dataset`."""
        g = monte_carlo_returns(dataset.rewards, episode_cuts(dataset.terminated, dataset.truncated, dataset.episode),
                                self.config.critic.gamma)
        return self.records[task].returns.normalize(g)

    # -- Algorithm 1 ------------------------------------------------------------------------------
    def learn_task(self, dataset: Dataset, *, old_datasets: Sequence[Dataset] | None = None, final: bool = False,
                   progress: TaskProgress | None = None,
                   on_phase: Callable[[CuGROLearner, TaskProgress], None] | None = None) -> TaskProgress:
        """Learn the next task from its dataset (Algorithm 1, one iteration of the outer loop).

        `progress` resumes a task whose first phases were done (from a phase checkpoint); `final`
        says that this is the sequence's last task (lets `state.train_on_final_task: false` skip
        the state model). `on_phase(learner, progress)` is called after every phase.
        """
        if self.method.joint:
            raise LearnerError("method 'multitask' learns all tasks at once: use learn_joint(datasets)")
        position = self.num_tasks if progress is None else progress.position
        self._check_dataset(dataset, f"task {position}")
        progress = progress or TaskProgress(position)
        if progress.complete:
            return progress
        if "replay" not in progress.phases_done:
            if position > 0 and position != self.num_tasks:
                raise LearnerError(f"task position {position} does not follow the {self.num_tasks} learned task(s)")
            old = None
            if self.method.state_source == "real" and position > 0:
                old = self._check_old_datasets(old_datasets, position)

            def replay_phase(stats: dict[str, Any]) -> None:
                progress.old_frame = self.frame.to_dict() if self.records else None
                if position == 0:
                    self._init_models(dataset.obs_dim, dataset.act_dim, position)
                else:
                    progress.replay = self._make_replay(len(dataset), position, old, stats)
                self._register(dataset)

            self._phase(progress, "replay", replay_phase, on_phase)
        self._run_training_phases(dataset, progress, final, on_phase)
        return progress

    def learn_joint(self, datasets: Sequence[Dataset], *, progress: TaskProgress | None = None,
                    on_phase: Callable[[CuGROLearner, TaskProgress], None] | None = None) -> TaskProgress:
        """Multitask: all datasets in one stage, from scratch (real data and real returns for every head)."""
        if not datasets:
            raise LearnerError("learn_joint needs at least one dataset")
        position = len(datasets) - 1
        progress = progress or TaskProgress(position)
        for k, d in enumerate(datasets):
            self._check_dataset(d, f"task {k}")
        if "replay" not in progress.phases_done:
            if self.num_tasks:
                raise LearnerError("learn_joint starts from an empty learner")

            def replay_phase(stats: dict[str, Any]) -> None:
                self._init_models(datasets[0].obs_dim, datasets[0].act_dim, position)
                for d in datasets:
                    self._register(d)
                progress.replay = self._real_replay(list(datasets[:-1]), range(position))

            self._phase(progress, "replay", replay_phase, on_phase)
        self._run_training_phases(datasets[-1], progress, True, on_phase)
        return progress

    def _run_training_phases(self, dataset: Dataset, progress: TaskProgress, final: bool, on_phase) -> None:
        position = progress.position
        m, c = self.method, self.config
        train_state = m.needs_state_model and (not final or c.state.train_on_final_task)
        if "state" not in progress.phases_done:
            self._phase(progress, "state", lambda stats: self._train_state_model(dataset, progress, stats)
                        if train_state else stats.update(skipped=True), on_phase)
        if "behavior" not in progress.phases_done:
            self._phase(progress, "behavior", lambda stats: self._train_behavior(dataset, progress, stats), on_phase)
        if "relabel" not in progress.phases_done:
            relabel = position > 0 and m.labels_from_old_critic and c.replay.regenerate_actions
            self._phase(progress, "relabel", lambda stats: self._relabel(progress, stats)
                        if relabel else stats.update(skipped=True), on_phase)
        if "critic" not in progress.phases_done:
            def critic_phase(stats: dict[str, Any]) -> None:
                self._train_critic(dataset, progress, stats)
                progress.replay = {}          # pseudo data is not kept in the finished checkpoint
                self.history.append({"position": position, "task": self.records[position].spec.to_dict(),
                                     "method": m.name, "phases": progress.phases})

            self._phase(progress, "critic", critic_phase, on_phase)

    def _phase(self, progress: TaskProgress, name: str, body: Callable[[dict[str, Any]], Any], on_phase) -> None:
        gen_seed = phase_seed(self.config.seed, progress.position, name)
        torch.manual_seed(gen_seed)
        stats: dict[str, Any] = {}
        exact_peak = reset_peak_memory()
        start = time.perf_counter()
        body(stats)
        stats["seconds"] = round(time.perf_counter() - start, 3)
        stats["peak_rss_mb"] = round(peak_memory_mb(exact_peak), 1)
        stats["peak_rss_scope"] = "phase" if exact_peak else "process"
        progress.phases[name] = stats
        progress.phases_done.append(name)
        self.log.info(self._phase_line(progress.position, name, stats))
        if on_phase is not None:
            on_phase(self, progress)

    def _phase_line(self, position: int, name: str, stats: dict[str, Any]) -> str:
        head = f"[{self.method.name} task {position}] {name:8s} {stats['seconds']:8.1f} s"
        if stats.get("skipped"):
            return f"{head}  (skipped)"
        parts = []
        for model in ("state", "behavior", "critic"):
            fs = stats.get(f"{model}_fit")
            if fs and fs["steps"]:
                parts.append(f"{model}: {fs['steps']} steps, {fs['samples_per_s']:,.0f} samples/s, "
                             f"loss {fs['final_loss']:.4f}")
        if stats.get("pseudo_samples"):
            parts.append(f"{stats['pseudo_samples']:,} pseudo samples at {stats['pseudo_per_s']:,.0f}/s")
        parts.append(f"peak RSS {stats['peak_rss_mb']:.0f} MiB ({stats['peak_rss_scope']})")
        return f"{head}  " + "; ".join(parts)

    # -- replay -----------------------------------------------------------------------------------
    def _generator(self, position: int, phase: str) -> torch.Generator:
        return torch.Generator(device=self.device).manual_seed(phase_seed(self.config.seed, position, phase) ^ 0x5EED)

    def _make_replay(self, real_count: int, position: int, old: list[Dataset] | None,
                     stats: dict[str, Any]) -> dict[str, np.ndarray]:
        """Replay data for old tasks 0..position-1, raw (denormalised) states/actions plus labels."""
        m = self.method
        if not m.replays:
            return {}
        if m.state_source == "real":
            return self._real_replay(old, range(position))
        if m.needs_state_model and self.state_model_tasks < position:
            raise LearnerError(f"the state model was trained on {self.state_model_tasks} task(s) but task "
                               f"{position - 1} must be replayed (was state.train_on_final_task false?)")
        n = max(1, round(self.config.replay.pseudo_ratio * real_count))
        gen = self._generator(position, "replay")
        states, actions, heads = [], [], []
        start = time.perf_counter()
        bar = self.log.bar(n * position, f"[{m.name} task {position}] pseudo samples")
        with bar, self._precision("generation"):
            for k in range(position):
                s_raw = self._pseudo_states(k, n, gen, bar)
                a_raw = self._pseudo_actions(s_raw, k, self.frame, gen)
                states.append(s_raw)
                actions.append(a_raw)
                heads.append(np.full(n, k, dtype=np.int64))
        seconds = time.perf_counter() - start
        replay = {"states": np.concatenate(states), "actions": np.concatenate(actions), "heads": np.concatenate(heads)}
        stats.update(pseudo_samples=int(n * position), pseudo_per_task=int(n),
                     pseudo_per_s=round(n * position / seconds, 1) if seconds > 0 else None)
        if m.labels_from_old_critic:
            with self._precision("relabel"):
                replay["labels"] = self._q_labels(replay, self.critic, self.frame)
        return replay

    def _real_replay(self, datasets: list[Dataset], tasks) -> dict[str, np.ndarray]:
        """Oracle/multitask: the real old data, labelled with each task's real normalised MC returns."""
        states, actions, heads, labels = [], [], [], []
        for k, d in zip(tasks, datasets, strict=True):
            states.append(d.obs)
            actions.append(d.actions)
            heads.append(np.full(len(d), k, dtype=np.int64))
            labels.append(self.mc_targets(d, k))
        return {"states": np.concatenate(states), "actions": np.concatenate(actions),
                "heads": np.concatenate(heads), "labels": np.concatenate(labels)}

    def _pseudo_states(self, task: int, n: int, gen: torch.Generator, bar) -> np.ndarray:
        """n raw states of old task `task`: p(s | k) (or noise) in task k's box, denormalised."""
        c = self.config.replay
        out = []
        for start in range(0, n, c.batch_size):
            count = min(c.batch_size, n - start)
            if self.method.state_source == "generated":
                with torch.no_grad():   # split across ranks under torchrun, the same rows on every rank
                    s_norm = sample_states(self.dist, self.state_model, task, count, c.steps, c.solver, gen)
            else:  # noise: N(0, noise_std^2) in the normalised box, clipped to [-1, 1]
                s_norm = torch.randn(count, self.state_dim, generator=gen, device=self.device)
                s_norm = (s_norm * c.noise_std).clamp_(-1.0, 1.0)
            out.append(self.records[task].state_norm.denormalize(_numpy(s_norm)))
            bar.update(count)
        return np.concatenate(out)

    def _pseudo_actions(self, s_raw: np.ndarray, task: int, frame: PolicyFrame, gen: torch.Generator) -> np.ndarray:
        """a_hat ~ mu(a | s_hat) for raw states, in and out of the behavior model's `frame`."""
        c = self.config.replay
        s_norm = frame.state_norm(task).normalize(s_raw)
        out = []
        with torch.no_grad():
            for start in range(0, len(s_norm), c.batch_size):
                a = sample_actions(self.dist, self.behavior, self._tensor(s_norm[start:start + c.batch_size]),
                                   c.steps, c.solver, gen, self._behavior_task(task))
                out.append(frame.action_norm(task).denormalize(_numpy(a)))
        return np.concatenate(out)

    def _q_labels(self, replay: dict[str, np.ndarray], critic: MultiHeadCritic, frame: PolicyFrame) -> np.ndarray:
        """Q_old^k(s_hat, a_hat) for every pseudo row (head = its old task), in the critic's `frame`."""
        s, a = frame.normalize(replay["states"], replay["actions"], replay["heads"])
        out = []
        with torch.no_grad():
            for start in range(0, len(s), 65536):
                sl = slice(start, start + 65536)
                q = critic(self._tensor(s[sl]), self._tensor(a[sl]), self._tensor(replay["heads"][sl], np.int64))
                out.append(_numpy(q))
        return np.concatenate(out)

    def _relabel(self, progress: TaskProgress, stats: dict[str, Any]) -> None:
        """Reference step: pseudo actions from the NEW behavior model, labels from the OLD critic."""
        replay = progress.replay
        gen = self._generator(progress.position, "relabel")
        start = time.perf_counter()
        actions = np.empty_like(replay["actions"])
        with self._precision("relabel"):
            for k in np.unique(replay["heads"]):
                rows = replay["heads"] == k
                actions[rows] = self._pseudo_actions(replay["states"][rows], int(k), self.frame, gen)
        replay["actions"] = actions
        seconds = time.perf_counter() - start
        stats.update(pseudo_samples=int(len(actions)),
                     pseudo_per_s=round(len(actions) / seconds, 1) if seconds > 0 else None)
        # The critic has not been trained on task K yet: it is still the frozen old critic, in the old frame.
        old_frame = PolicyFrame.from_dict(progress.old_frame, self.records)
        with self._precision("relabel"):
            replay["labels"] = self._q_labels(replay, self.critic, old_frame)

    # -- training phases --------------------------------------------------------------------------
    def _behavior_task(self, task: int) -> int | None:
        """The behavior model's condition when sampling for one task: `task` if it is task-conditioned."""
        return int(task) if self.behavior.task_conditioned else None

    def _fit_diffusion(self, model, c, phase: str, label: str, data: tuple[torch.Tensor, ...], position: int):
        """Train `model.loss(*data)` (state model: states, task ids; behavior: states, actions[, task ids])
        with rank-sharded batches, seeded noise and DDP when distributed; returns the fit statistics."""
        first = data[0]
        d = self.dist
        plan = batch_plan(c.batch_size, c.lr, self.config.distributed, d.world_size, f"{phase}.batch_size")
        sampler = IndexSampler(len(first), plan.per_rank, phase_seed(self.config.seed, position, f"{phase}/sampler"),
                               d.rank, d.world_size)
        gen = self._generator(position, phase)
        run = d.data_parallel(model)

        def step():
            idx = sampler.next().to(self.device)
            with self._precision(phase):   # the backward pass runs outside: fp32 master weights and Adam
                loss = run(lambda m: m.loss(*(x[idx] for x in data), generator=gen, shard=d.shard))
            return loss, len(idx)

        model.train()
        fs = fit(step, model.parameters(), steps_for(c.steps, c.epochs, len(first), plan.global_batch), plan.lr,
                 c.grad_clip, f"[{self.method.name} task {position}] {label}", self.log, self.config.log_every,
                 dist=d)
        model.eval()
        return fs

    def _train_state_model(self, dataset: Dataset, progress: TaskProgress, stats: dict[str, Any]) -> None:
        c, position = self.config.state, progress.position
        parts = [self.records[position].state_norm.normalize(dataset.obs)]
        tasks = [np.full(len(dataset), position, dtype=np.int64)]
        replay = progress.replay
        if replay and self.method.state_source == "generated":
            for k in np.unique(replay["heads"]):
                rows = replay["heads"] == k
                parts.append(self.records[int(k)].state_norm.normalize(replay["states"][rows]))
                tasks.append(replay["heads"][rows])
        x = self._tensor(np.concatenate(parts))
        ids = self._tensor(np.concatenate(tasks), np.int64)
        fs = self._fit_diffusion(self.state_model, c, "state", "state model", (x, ids), position)
        self.state_model_tasks = position + 1
        stats.update(rows=int(len(x)), state_fit=fs.to_dict())

    def _policy_rows(self, dataset: Dataset, progress: TaskProgress) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Real rows of the current task + replayed rows, raw, with their task ids."""
        position = progress.position
        states, actions = [dataset.obs], [dataset.actions]
        tasks = [np.full(len(dataset), position, dtype=np.int64)]
        replay = progress.replay
        if replay:
            states.append(replay["states"])
            actions.append(replay["actions"])
            tasks.append(replay["heads"])
        return np.concatenate(states), np.concatenate(actions), np.concatenate(tasks)

    def _train_behavior(self, dataset: Dataset, progress: TaskProgress, stats: dict[str, Any]) -> None:
        c, position = self.config.behavior, progress.position
        s_raw, a_raw, tasks = self._policy_rows(dataset, progress)
        s_norm, a_norm = self.frame.normalize(s_raw, a_raw, tasks)
        data = (self._tensor(s_norm), self._tensor(a_norm))
        if self.behavior.task_conditioned:
            data += (self._tensor(tasks, np.int64),)
        fs = self._fit_diffusion(self.behavior, c, "behavior", "behavior model", data, position)
        stats.update(rows=int(len(data[0])), real_rows=int(len(dataset)), behavior_fit=fs.to_dict())

    def _train_critic(self, dataset: Dataset, progress: TaskProgress, stats: dict[str, Any]) -> None:
        c, position, seed = self.config.critic, progress.position, self.config.seed
        critic = self.critic
        torch.manual_seed(phase_seed(seed, position, "critic/heads"))
        critic.ensure_heads(self.num_tasks)
        critic.to(self.device)
        s_norm, a_norm = self.frame.normalize(dataset.obs, dataset.actions, np.full(len(dataset), position))
        real = (self._tensor(s_norm), self._tensor(a_norm), self._tensor(self.mc_targets(dataset, position)))

        # Distillation pairs per old head k: (s_hat, a_hat, Q_old^k(s_hat, a_hat)), normalised in the NEW frame.
        replay = progress.replay
        pseudo: list[tuple[int, torch.Tensor, torch.Tensor, torch.Tensor]] = []
        if self.method.distill and c.distill_lambda > 0 and replay and "labels" in replay:
            ps, pa = self.frame.normalize(replay["states"], replay["actions"], replay["heads"])
            for k in np.unique(replay["heads"]):
                rows = replay["heads"] == k
                pseudo.append((int(k), self._tensor(ps[rows]), self._tensor(pa[rows]),
                               self._tensor(replay["labels"][rows])))
        plan = batch_plan(c.batch_size, c.lr, self.config.distributed, self.dist.world_size, "critic.batch_size")
        steps = steps_for(c.steps, c.epochs, len(dataset), plan.global_batch)
        fits: list[FitStats] = []
        for iteration in range(1, c.value_iterations + 1):
            if iteration > 1:   # SfBC in-sample planning: re-target head K with V from the current models
                real = (real[0], real[1], self._tensor(self._planned_targets(dataset, position, iteration)))
            step = self._critic_step(position, real, pseudo, phase_seed(seed, position, f"critic/{iteration}"))
            critic.train()
            desc = f"[{self.method.name} task {position}] critic"
            fits.append(fit(step, critic.parameters(), steps, plan.lr, c.grad_clip,
                            desc + (f" (iteration {iteration})" if c.value_iterations > 1 else ""),
                            self.log, self.config.log_every, dist=self.dist))
            critic.eval()
        total = FitStats(sum(f.steps for f in fits), sum(f.samples for f in fits), sum(f.seconds for f in fits),
                         fits[-1].final_loss, [x for f in fits for x in f.losses])
        stats.update(rows=int(len(dataset)), pseudo_rows=int(sum(len(p[1]) for p in pseudo)),
                     distilled_heads=[p[0] for p in pseudo], critic_fit=total.to_dict())

    def _critic_step(self, head: int, real: tuple[torch.Tensor, ...],
                     pseudo: list[tuple[int, torch.Tensor, torch.Tensor, torch.Tensor]], seed: int):
        """The critic's loss on one batch: real rows of task K plus `pseudo_batch_size` rows per old head."""
        c, d = self.config.critic, self.dist
        lam = c.distill_lambda
        real_s, real_a, real_y = real
        dc = self.config.distributed
        real_batch = batch_plan(c.batch_size, c.lr, dc, d.world_size, "critic.batch_size").per_rank
        pseudo_batch = batch_plan(c.pseudo_batch_size or c.batch_size, c.lr, dc, d.world_size,
                                  "critic.pseudo_batch_size").per_rank
        real_sampler = IndexSampler(len(real_s), real_batch, seed, d.rank, d.world_size)
        pseudo_samplers = [IndexSampler(len(p[1]), pseudo_batch, seed + 1 + k, d.rank, d.world_size)
                           for k, p in enumerate(pseudo)]
        # Without pseudo pairs only head K is in the loss: the other heads get no gradient.
        run = d.data_parallel(self.critic, find_unused_parameters=not pseudo and self.critic.num_heads > 1)

        def loss_of(critic: MultiHeadCritic, idx: torch.Tensor, picks: list[torch.Tensor]) -> torch.Tensor:
            # (Q^K(s, a) - G_tilde)^2 on D_K
            loss = torch.mean((critic(real_s[idx], real_a[idx], head) - real_y[idx]) ** 2)
            if not pseudo:
                return loss
            q_all = critic.all_heads(torch.cat([ps[i] for (_, ps, _, _), i in zip(pseudo, picks, strict=True)]),
                                     torch.cat([pa[i] for (_, _, pa, _), i in zip(pseudo, picks, strict=True)]))
            at = 0
            for (k, _, _, labels), i in zip(pseudo, picks, strict=True):
                # + lambda * sum_{k<K} mean (Q^k(s_hat, a_hat) - Q_old^k(s_hat, a_hat))^2
                loss = loss + lam * torch.mean((q_all[at:at + len(i), k] - labels[i]) ** 2)
                at += len(i)
            return loss

        def step() -> tuple[torch.Tensor, int]:
            idx = real_sampler.next().to(real_s.device)
            picks = [sampler.next().to(real_s.device) for sampler in pseudo_samplers]
            with self._precision("critic"):
                loss = run(loss_of, idx, picks)
            return loss, len(idx) + sum(len(i) for i in picks)

        return step

    def _planned_targets(self, dataset: Dataset, position: int, iteration: int) -> np.ndarray:
        """Normalised SfBC targets R_n = r_n + gamma max(R_{n+1}, V(s_{n+1})) for head `position`."""
        gen = self._generator(position, f"critic/values/{iteration}")
        v_norm = self.state_values(dataset.next_obs, position, gen)
        v = self.records[position].returns.denormalize(v_norm)
        cuts = episode_cuts(dataset.terminated, dataset.truncated, dataset.episode)
        g = planned_returns(dataset.rewards, cuts, v, self.config.critic.gamma)
        return self.records[position].returns.normalize(g)

    def state_values(self, states_raw: np.ndarray, task: int, gen: torch.Generator) -> np.ndarray:
        """V^k(s) = sum_m softmax(alpha Q^k(s, a_m)) Q^k(s, a_m), a_m ~ mu(a | s) (normalised units)."""
        a_cfg = self.config.acting
        s_norm = self.frame.state_norm(task).normalize(states_raw)
        out = []
        with torch.no_grad(), self._precision("critic"):    # the critic phase's planned targets
            for start in range(0, len(s_norm), 1024):
                s = self._tensor(s_norm[start:start + 1024])
                cand = self.behavior.sample(s, steps=a_cfg.steps, solver=a_cfg.solver, generator=gen,
                                            num_per_state=a_cfg.num_candidates, task_ids=self._behavior_task(task))
                q = self.critic(s.repeat_interleave(a_cfg.num_candidates, 0), cand, task).view(len(s), -1)
                w = torch.softmax(a_cfg.alpha * q, dim=1)
                out.append(_numpy((w * q).sum(dim=1)))
        return np.concatenate(out)

    # -- acting (for evaluation and the policy node) ----------------------------------------------
    def act_batch(self, obs: np.ndarray, task: int, deterministic: bool = False,
                  generator: torch.Generator | None = None) -> np.ndarray:
        """Raw observations (B, state_dim) of task `task` -> raw actions (B, action_dim), SfBC selection."""
        from cugro_ros.core.acting import select_actions

        if not 0 <= task < self.num_tasks or self.critic is None or task >= self.critic.num_heads:
            raise LearnerError(f"task index {task} has not been learned (known: 0..{self.num_tasks - 1})")
        a_cfg = self.config.acting
        s = self._tensor(self.frame.state_norm(task).normalize(np.asarray(obs, dtype=np.float64)))

        def q_fn(states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
            return self.critic(states, actions, task)

        with self._precision("acting"):
            a = select_actions(self.behavior, q_fn, s, a_cfg.num_candidates, a_cfg.alpha, a_cfg.num_selected,
                               deterministic, a_cfg.steps, a_cfg.solver, generator, self._behavior_task(task))
        raw = self.frame.action_norm(task).denormalize(_numpy(a))
        rec = self.records[task]
        return np.clip(raw, rec.action_low, rec.action_high)

    # -- checkpoints --------------------------------------------------------------------------------
    def manifest(self, progress: TaskProgress | None = None) -> dict[str, Any]:
        complete = progress is None or progress.complete
        return {
            "kind": "complete" if complete else "partial",
            "method": self.method.name,
            "config": self.config.to_dict(),
            # What each phase computed in (`auto` resolved on this device); the weights are fp32 whatever
            # it says, so the checkpoint loads and acts at any precision.
            "precision": {name: resolve_precision(value, self.device)
                          for name, value in dataclasses.asdict(self.config.precision).items()},
            "dims": {"state_dim": self.state_dim, "action_dim": self.action_dim},
            "tasks": [r.to_dict() for r in self.records],
            "frame": self.frame.to_dict(),
            "state_model_tasks": self.state_model_tasks,
            "critic_heads": self.critic.num_heads if self.critic else 0,
            "history": self.history,
            "progress": None if complete else progress.to_dict(),
            "cugro_ros_version": __version__,
        }

    def weights(self) -> dict[str, dict[str, torch.Tensor]]:
        out = {}
        if self.behavior is not None:
            out["behavior"] = self.behavior.state_dict()
            out["critic"] = self.critic.state_dict()
        if self.state_model is not None:
            out["state"] = self.state_model.state_dict()
        return out

    def replay_arrays(self, progress: TaskProgress | None) -> dict[str, np.ndarray] | None:
        return progress.replay if progress is not None and not progress.complete and progress.replay else None

    @classmethod
    def from_checkpoint(cls, path, log: ProgressLog | None = None, config: CuGROConfig | None = None,
                        load_state_model: bool = True) -> tuple[CuGROLearner, TaskProgress | None]:
        """Rebuild the learner (and the in-progress task, for a phase checkpoint) from a directory.

        `config` replaces the stored config (the caller checks that it is compatible); acting needs no
        state model (`load_state_model=False`).
        """
        manifest = read_manifest(path)
        try:
            stored = CuGROConfig.from_dict(manifest["config"], f"{path}/manifest.json config")
            learner = cls(config or stored, manifest["method"], log)
            learner.records.extend(TaskRecord.from_dict(t) for t in manifest["tasks"])
            learner.frame = PolicyFrame.from_dict(manifest["frame"], learner.records)
            learner.state_model_tasks = int(manifest["state_model_tasks"])
            learner.history = list(manifest["history"])
            dims = manifest["dims"]
            heads = int(manifest["critic_heads"])
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, CheckpointError):
                raise
            raise CheckpointError(f"checkpoint {path}/manifest.json: malformed: {exc!r}") from exc
        if dims["state_dim"] is not None:
            with_state = load_state_model and "state" in manifest["files"]
            learner._build_models(int(dims["state_dim"]), int(dims["action_dim"]), with_state)
            learner.critic.ensure_heads(heads)
            learner.critic.to(learner.device)
            load_into(learner.behavior, read_weights(path, manifest, "behavior"), f"{path}/behavior.pt")
            load_into(learner.critic, read_weights(path, manifest, "critic"), f"{path}/critic.pt")
            if learner.state_model is not None:
                load_into(learner.state_model, read_weights(path, manifest, "state"), f"{path}/state.pt")
            for model in (learner.behavior, learner.critic, learner.state_model):
                if model is not None:
                    model.eval()
        progress = None
        if manifest.get("kind") == "partial":
            progress = TaskProgress.from_dict(manifest["progress"], read_arrays(path, manifest))
        return learner, progress

    def copy_models(self) -> dict[str, torch.nn.Module]:
        """Frozen deep copies (for tests and diagnostics)."""
        return {name: copy.deepcopy(m).eval() for name, m in
                (("behavior", self.behavior), ("state", self.state_model), ("critic", self.critic)) if m is not None}
