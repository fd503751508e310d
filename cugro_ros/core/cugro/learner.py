"""`CuGROLearner`: Algorithm 1 of the CuGRO appendix, task by task, phase by phase.

`learn_task(D_K)` runs these phases (each can be checkpointed; `on_phase` is called after each). The
replay phase and the relabel step are replay.py's functions, the checkpoints learner_checkpoint.py's;
the learner calls them on its state (learner_state.py), the training phases are its own methods.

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

Normalisation (see docs/learner.md, "Normalisation frames"): the state model always works in per-task min-max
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

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch

from cugro_ros.core.cugro import learner_checkpoint
from cugro_ros.core.cugro.config import CuGROConfig
from cugro_ros.core.cugro.critic import MultiHeadCritic
from cugro_ros.core.cugro.distributed import batch_plan
from cugro_ros.core.cugro.errors import LearnerError
from cugro_ros.core.cugro.learner_state import LearnerState, to_numpy
from cugro_ros.core.cugro.loops import (
    FitStats,
    IndexSampler,
    fit,
    peak_memory_mb,
    reset_peak_memory,
    steps_for,
)
from cugro_ros.core.cugro.records import (
    PolicyFrame,
    TaskProgress,
    TaskRecord,
    dataset_fingerprint,
    phase_seed,
    union_normalizer,
)
from cugro_ros.core.cugro.replay import generate_replay, real_replay, relabel
from cugro_ros.core.cugro.returns import ReturnStats, episode_cuts, monte_carlo_returns, planned_returns
from cugro_ros.core.cugro.teacher import TeacherTargets, frame_map, frozen_copy
from cugro_ros.core.data import Dataset
from cugro_ros.core.finite import ObservationError, check_model_input
from cugro_ros.core.normalize import MinMaxNormalizer
from cugro_ros.core.progress import ProgressLog
from cugro_ros.core.tasks import action_bounds

PHASES = ("replay", "state", "behavior", "relabel", "critic")

__all__ = ["PHASES", "CuGROLearner", "LearnerError", "PolicyFrame", "TaskProgress", "TaskRecord", "dataset_fingerprint",
           "phase_seed", "union_normalizer"]


class CuGROLearner(LearnerState):
    """Algorithm 1 on the learner's state (learner_state.py: the three models, the per-task records, the
    frame). One instance per run of a method."""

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
                    progress.replay = generate_replay(self, len(dataset), position, old, stats)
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
                progress.replay = real_replay(self, list(datasets[:-1]), range(position))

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
            regenerate = position > 0 and m.labels_from_old_critic and c.replay.regenerate_actions
            self._phase(progress, "relabel", lambda stats: relabel(self, progress, stats)
                        if regenerate else stats.update(skipped=True), on_phase)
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

    # -- registering a task -----------------------------------------------------------------------
    def _init_models(self, state_dim: int, action_dim: int, position: int) -> None:
        torch.manual_seed(phase_seed(self.config.seed, position, "init"))
        self._build_models(state_dim, action_dim, self.method.needs_state_model)

    def _make_record(self, dataset: Dataset) -> TaskRecord:
        returns = monte_carlo_returns(dataset.rewards, episode_cuts(dataset.terminated, dataset.truncated,
                                                                    dataset.episode), self.config.critic.gamma)
        low, high = action_bounds(dataset.spec)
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

    # -- training phases --------------------------------------------------------------------------
    def _fit_model(self, model, c, phase: str, label: str, data: tuple[torch.Tensor, ...], position: int,
                   precision: str | None = None, teacher: TeacherTargets | None = None, stage: str = "",
                   epochs: float | None = None, loss_options: dict[str, Any] | None = None):
        """Train `model.loss(*data)` (state model: states, task ids; behavior and one-pass model: states,
        actions[, task ids]) with rank-sharded batches, seeded noise and DDP when distributed, in the
        precision of `precision` (default: `phase`), the replayed rows on `teacher`'s targets if given,
        for `epochs` passes if given (else the config's steps or epochs); `stage` names a second fit in
        one phase (its own seeds); `loss_options` are passed to `model.loss`. Returns the fit statistics."""
        first = data[0]
        d = self.dist
        plan = batch_plan(c.batch_size, c.lr, self.config.distributed, d.world_size, f"{phase}.batch_size")
        seeds = phase + (f"/{stage}" if stage else "")
        sampler = IndexSampler(len(first), plan.per_rank, phase_seed(self.config.seed, position, f"{seeds}/sampler"),
                               d.rank, d.world_size)
        gen = self._generator(position, seeds)
        run = d.data_parallel(model)

        def step():
            idx = sampler.next().to(self.device)
            with self._precision(precision or phase):   # the backward pass runs outside: fp32 weights and Adam
                extra = dict(loss_options or {})
                if teacher is not None:
                    extra["target"] = teacher.for_rows(idx)
                loss = run(lambda m: m.loss(*(x[idx] for x in data), generator=gen, shard=d.shard, **extra))
            return loss, len(idx)

        model.train()
        steps = steps_for(c.steps, c.epochs if epochs is None else epochs, len(first), plan.global_batch)
        fs = fit(step, model.parameters(), steps, plan.lr,
                 c.grad_clip, f"[{self.method.name} task {position}] {label}", self.log, self.config.log_every,
                 dist=d, tag=f"task_{position:02d}/{label.replace(' ', '_')}", ema=getattr(c, "ema", 0.0))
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
        teacher = None
        if c.distill and len(parts) > 1:   # ours: per-task frames never move, so the map is the identity
            net = frozen_copy(self.state_model.net)
            teacher = TeacherTargets(net, ids != position, self.state_model.task_condition(ids),
                                     torch.ones_like(x), torch.zeros_like(x))
        fs = self._fit_model(self.state_model, c, "state", "state model", (x, ids), position, teacher=teacher)
        self.state_model_tasks = position + 1
        stats.update(rows=int(len(x)), state_fit=fs.to_dict(), distilled_rows=teacher.rows if teacher else 0)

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
        options = {"condition_dropout": c.condition_dropout} if c.condition_dropout > 0 else None
        teacher = None
        if c.distill and progress.replay and self.method.state_source in ("generated", "noise"):
            teacher = self._behavior_teacher(s_raw, tasks, position, progress)   # before any step of this task
        if c.newest_first_epochs > 0 and progress.replay:   # ours: the new task alone first (real rows lead)
            real = tuple(x[:len(dataset)] for x in data)
            fn = self._fit_model(self.behavior, c, "behavior", "behavior model (newest task)", real, position,
                                 stage="newest", epochs=c.newest_first_epochs, loss_options=options)
            stats.update(newest_first_fit=fn.to_dict())
        fs = self._fit_model(self.behavior, c, "behavior", "behavior model", data, position, teacher=teacher,
                             loss_options=options)
        stats.update(rows=int(len(data[0])), real_rows=int(len(dataset)), behavior_fit=fs.to_dict(),
                     distilled_rows=teacher.rows if teacher else 0)
        if self.one_pass is not None:   # ours: the same rows, the one-pass model (core/cugro/one_pass.py)
            fo = self._fit_model(self.one_pass, self.config.one_pass, "one_pass", "one-pass model", data, position,
                                 precision="behavior")
            stats.update(one_pass_fit=fo.to_dict())

    def _behavior_teacher(self, s_raw: np.ndarray, tasks: np.ndarray, position: int,
                          progress: TaskProgress) -> TeacherTargets:
        """The behaviour model as it was before this task (its weights are untouched until this phase) as the
        teacher of the replayed rows, each seen through the frame it was trained in (`progress.old_frame`)."""
        old = PolicyFrame.from_dict(progress.old_frame, self.records)
        action_dim = self.action_dim
        s_old = np.zeros_like(s_raw, dtype=np.float64)
        scale, offset = np.ones((len(s_raw), action_dim)), np.zeros((len(s_raw), action_dim))
        pseudo = tasks != position
        for k in np.unique(tasks[pseudo]):
            rows = tasks == k
            s_old[rows] = old.state_norm(int(k)).normalize(s_raw[rows])
            scale[rows], offset[rows] = frame_map(self.frame.action_norm(int(k)), old.action_norm(int(k)),
                                                  action_dim)
        ids = self._tensor(tasks, np.int64) if self.behavior.task_conditioned else None
        cond = self.behavior.condition(self._tensor(s_old), ids)
        return TeacherTargets(frozen_copy(self.behavior.net), self._tensor(pseudo, np.bool_), cond,
                              self._tensor(scale), self._tensor(offset))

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
        if c.warm_steps is not None and position > 0 and not self.method.joint:
            steps = c.warm_steps     # the critic starts from task K-1's: docs/learner.md, "A warm critic"
        fits: list[FitStats] = []
        for iteration in range(1, c.value_iterations + 1):
            if iteration > 1:   # SfBC in-sample planning: re-target head K with V from the current models
                real = (real[0], real[1], self._tensor(self._planned_targets(dataset, position, iteration)))
            step = self._critic_step(position, real, pseudo, phase_seed(seed, position, f"critic/{iteration}"))
            critic.train()
            desc = f"[{self.method.name} task {position}] critic"
            fits.append(fit(step, critic.parameters(), steps, plan.lr, c.grad_clip,
                            desc + (f" (iteration {iteration})" if c.value_iterations > 1 else ""),
                            self.log, self.config.log_every, dist=self.dist,
                            tag=f"task_{position:02d}/critic" + (f"_{iteration}" if c.value_iterations > 1 else "")))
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
                                            num_per_state=a_cfg.num_candidates, task_ids=self._behavior_task(task),
                                            shared_per_state=a_cfg.shared_candidates)
                q = self.critic(s.repeat_interleave(a_cfg.num_candidates, 0), cand, task).view(len(s), -1)
                w = torch.softmax(a_cfg.alpha * q, dim=1)
                out.append(to_numpy((w * q).sum(dim=1)))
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

        candidates = self.behavior
        if a_cfg.candidates == "iqn":
            if self.one_pass is None:
                raise LearnerError("acting.candidates is 'iqn' but this learner has no one-pass model "
                                   "(it was trained with one_pass.enabled: false)")
            candidates = self.one_pass
        with self._precision("acting"):
            a = select_actions(candidates, q_fn, s, a_cfg.num_candidates, a_cfg.alpha, a_cfg.num_selected,
                               deterministic, a_cfg.steps, a_cfg.solver, generator, self._behavior_task(task),
                               a_cfg.shared_candidates)
        raw = self.frame.action_norm(task).denormalize(to_numpy(a))
        rec = self.records[task]
        return np.clip(raw, rec.action_low, rec.action_high)

    # -- checkpoints (learner_checkpoint.py) --------------------------------------------------------
    def manifest(self, progress: TaskProgress | None = None) -> dict[str, Any]:
        return learner_checkpoint.manifest(self, progress)

    def weights(self) -> dict[str, dict[str, torch.Tensor]]:
        return learner_checkpoint.weights(self)

    def replay_arrays(self, progress: TaskProgress | None) -> dict[str, np.ndarray] | None:
        return learner_checkpoint.replay_arrays(progress)

    @classmethod
    def from_checkpoint(cls, path, log: ProgressLog | None = None, config: CuGROConfig | None = None,
                        load_state_model: bool = True) -> tuple[CuGROLearner, TaskProgress | None]:
        """The learner (and the in-progress task) of a checkpoint directory: `learner_checkpoint.restore`."""
        return learner_checkpoint.restore(cls, path, log, config, load_state_model)
