"""The CuGRO learner's hyperparameters: one typed dataclass with nested sections, loaded from YAML.

Profiles live in `config/learner_<name>.yaml` (`test`, `cpu`, `paper`); `load_config("cpu")`
resolves a profile name, `load_config("my.yaml")` a path. Every key of a YAML file must name a
field below: an unknown key, a wrong type or an out-of-range value raises `ConfigError` with the
file and the dotted key (`critic.hidden_dim`), so a typo never silently falls back to a default.
A key that another key overrides (`behavior.steps` beside `behavior.epochs`, `one_pass.*` with the model
off) is refused the same way, naming both keys and where each was set (`ineffective_keys`).

Paper values (the seed's Tables 5 and 6) are noted next to each field; `config/learner_paper.yaml`
sets them all.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from cugro_ros.core.diffusion.samplers import DEFAULT_SOLVER, DEFAULT_STEPS
from cugro_ros.core.profiles import ConfigError, build_dataclass, find_profile

__all__ = ["ConfigError", "CuGROConfig", "load_config"]

POLICY_FRAMES = ("global", "task")
BATCH_MODES = ("global", "per_rank")
LR_SCALINGS = ("none", "linear", "sqrt")
BACKENDS = ("auto", "gloo", "nccl")
CANDIDATE_SOURCES = ("diffusion", "iqn")


@dataclass
class NetConfig:
    """The dense U-Net score network (design note: down 512 -> 256 -> 128, mid 128, up 256 -> 512)."""

    widths: list[int] = field(default_factory=lambda: [512, 256, 128])  # paper: [512, 256, 128]
    embed_dim: int = 128         # time and condition embedding size fed to the blocks
    fourier_features: int = 64   # Gaussian Fourier features of t (fixed, scale 30)
    fourier_scale: float = 30.0

    def to_net_config(self) -> dict[str, Any]:
        """The mapping `DenseUNetConfig.from_any` takes."""
        return {"widths": list(self.widths), "embed_dim": self.embed_dim,
                "fourier_features": self.fourier_features, "fourier_scale": self.fourier_scale}


@dataclass
class DiffusionConfig:
    """The VP-SDE schedule shared by both generative models (Table 5)."""

    beta_min: float = 0.1
    beta_max: float = 20.0


@dataclass
class GenerativeConfig:
    """One diffusion model's training (behavior mu(a|s) or state p(s|k)). Table 5."""

    net: NetConfig = field(default_factory=NetConfig)
    lr: float = 1e-4             # paper: Adam 1e-4
    batch_size: int = 4096       # paper: 4096
    steps: int = 1000            # gradient steps per task when `epochs` is null
    epochs: float | None = None  # paper: 600 passes over real + pseudo data (then `steps` may not be set)
    grad_clip: float = 1.0       # reference clips the gradient norm at 1.0; 0 = off
    # ours (not in the paper or the reference code): the phase ends with an exponential moving average
    # of the weights, w_ema <- ema * w_ema + (1 - ema) * w after each step, started from the phase's
    # first weights; 0 = off (the last iterate, as the paper). docs/learner.md, "Weight averaging".
    ema: float = 0.0
    # ours: replayed rows regress the frozen previous model's noise prediction at the same (x_t, t) instead
    # of the noise drawn for them (real rows keep the paper's target); docs/learner.md, "Distilling the
    # replayed rows". False = the paper.
    distill: bool = False
    # behavior model only, ours: before the union of real and replayed rows, this many passes over the new
    # task's real rows alone (what finetune's model gets), the teacher taken before them; 0 = off (the paper).
    # docs/learner.md, "The newest task first".
    newest_first_epochs: float = 0.0
    train_on_final_task: bool = True  # state model only: False skips it on a sequence's known last task
    # behavior model only: True learns mu(a | s, k), the task's one-hot beside the state (not the paper's
    # mu(a | s)); pseudo actions of old task k and acting on task k condition on k. docs/learner.md.
    task_conditioned: bool = False
    # behavior model only, ours: the task one-hot of this fraction of each batch's rows is zeroed, so one
    # network also learns mu(a | s) over the union and shares it across tasks (acting and replay keep the
    # one-hot); 0 = off. No effect on mu(a | s). docs/learner.md, "Condition dropout".
    condition_dropout: float = 0.0


@dataclass
class CriticConfig:
    """Multi-head critic Q^k(s, a): 3 Linear+SiLU trunk layers, one Linear head per task. Table 6."""

    hidden_dim: int = 512        # reference 512; the appendix text says 256
    num_layers: int = 3
    lr: float = 1e-3             # reference code 1e-3 (Table 6 says 1e-4)
    batch_size: int = 4096       # paper: 4096
    steps: int = 1000
    epochs: float | None = None  # paper: 100 passes over D_K
    # ours: gradient steps on every task after the first, whose critic starts from the previous task's
    # (not multitask, which starts afresh); null = `steps` / `epochs` as on the first task (the paper).
    # docs/learner.md, "A warm critic".
    warm_steps: int | None = None
    pseudo_batch_size: int | None = None  # pseudo pairs per old task per step; null = batch_size
    distill_lambda: float = 1.0  # lambda in front of the distillation sum (reference 1)
    gamma: float = 0.99          # discount of the Monte-Carlo targets
    std_floor: float = 0.1       # targets normalised by max(std, std_floor) per task
    value_iterations: int = 1    # SfBC in-sample planning rounds; 1 = Monte-Carlo returns only (Table 6)
    grad_clip: float = 0.0


@dataclass
class ReplayConfig:
    """Generative replay: how many pseudo samples, drawn how."""

    pseudo_ratio: float = 1.0    # N = pseudo_ratio * |D_K| pseudo samples per old task (reference 1)
    solver: str = "dpm_solver_3"  # reference: DPM-Solver order 3
    steps: int = 100             # reference: 100 diffusion steps for generation
    batch_size: int = 4096       # samples per generation pass (memory, not results)
    regenerate_actions: bool = True  # redraw a_hat with the new behavior model before the critic (reference)
    noise_std: float = 1.0       # `noise` baseline: N(0, noise_std^2) states in the normalised frame


@dataclass
class OnePassConfig:
    """Ours (seed 001's generative actor, not in the CuGRO paper): an IQN behaviour model G(s[, k], tau)
    fitted in the behavior phase on the diffusion model's rows (real + replayed), Huber quantile loss;
    `acting.candidates: iqn` then draws the M candidates in one forward pass (core/cugro/one_pass.py).
    Task-conditioned exactly when `behavior.task_conditioned` is."""

    enabled: bool = False
    hidden: list[int] = field(default_factory=lambda: [256, 256])
    features: int = 64           # cosine embedding features per action dimension
    lr: float = 3e-4
    batch_size: int = 256
    steps: int = 4000            # gradient steps per task when `epochs` is null
    epochs: float | None = None
    kappa: float = 0.1           # Huber threshold in the normalised action space [-1, 1]
    grad_clip: float = 0.0


@dataclass
class ActingConfig:
    """SfBC selection at decision time (design note, "Acting")."""

    candidates: str = "diffusion"    # diffusion: the behavior model's ODE; iqn: the one-pass model (ours)
    solver: str = DEFAULT_SOLVER     # dpmpp_2m (core/diffusion/samplers.py)
    steps: int = DEFAULT_STEPS       # SfBC acts with 15 steps
    num_candidates: int = 32     # M
    alpha: float = 100.0         # softmax(alpha * Q^k)
    num_selected: int = 4        # drawn without replacement and averaged (1 for manipulation)
    # ours: this many of the M candidates come from the shared mu(a | s) of a behaviour model trained with
    # behavior.condition_dropout > 0 (its task one-hot zeroed), the rest from mu(a | s, k); head k chooses
    # among all M. 0 = off. docs/learner.md, "Shared candidates".
    shared_candidates: int = 0


@dataclass
class PrecisionConfig:
    """Compute precision per phase (core/precision.py): fp32, bf16 (autocast with fp32 master weights,
    fp32 losses and fp32 ODE state), or auto (bf16 where the device has bf16 matrix units, else fp32).
    Ours: the paper trains in fp32 (docs/learner.md "Precision")."""

    state: str = "fp32"          # state-model training
    behavior: str = "fp32"       # behaviour-model training
    critic: str = "fp32"         # critic training (and its planned targets' state values)
    generation: str = "fp32"     # pseudo-sample generation: p(s | k), then mu(a | s)
    relabel: str = "fp32"        # pseudo actions and Q labels of old heads before the critic phase
    acting: str = "fp32"         # SfBC decisions (policy node, evaluation)


@dataclass
class NormalizationConfig:
    # "global": the behavior model and critic see states/actions min-max normalised with the union
    # of all seen tasks' bounds (grows as tasks arrive); "task": with the task's own normaliser
    # (the reference code). The state model always uses per-task normalisers. See docs/learner.md.
    policy_frame: str = "global"


@dataclass
class EvaluationConfig:
    episodes: int = 10           # reference: 10 episodes per task, fixed seeds
    seed: int = 1000             # episode e is reset with seed + e
    deterministic: bool = False  # True: arg-max over candidates instead of sampling 4


@dataclass
class DistributedConfig:
    """Data-parallel training under torchrun (docs/scale-out.md); nothing changes in a single process.

    Each `*.batch_size` above is read as the global batch (`batch_mode: global`, split evenly across
    the ranks: a 2-rank run equals a 1-process run with the same config) or as the batch of each rank
    (`per_rank`: global batch = batch_size x world size). The learning rate is multiplied by
    (global batch / batch_size)^p with p = 0 (`none`), 1 (`linear`) or 1/2 (`sqrt`), so it only
    changes with `per_rank`.
    """

    batch_mode: str = "global"
    lr_scaling: str = "none"
    backend: str = "auto"        # auto: nccl when device is cuda, gloo on cpu
    timeout_s: float = 1800.0    # a collective waiting longer than this fails (a hung or lost rank)


@dataclass
class CuGROConfig:
    seed: int = 0
    max_tasks: int = 8           # task slots of the state model's one-hot condition and critic heads
    torch_threads: int = 1       # 0 leaves torch's default
    device: str = "cpu"          # "cpu", "cuda", "cuda:1": where the models train and act
    log_every: int = 50          # progress-bar refresh (steps)
    diffusion: DiffusionConfig = field(default_factory=DiffusionConfig)
    behavior: GenerativeConfig = field(default_factory=GenerativeConfig)
    state: GenerativeConfig = field(default_factory=GenerativeConfig)
    critic: CriticConfig = field(default_factory=CriticConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    acting: ActingConfig = field(default_factory=ActingConfig)
    one_pass: OnePassConfig = field(default_factory=OnePassConfig)
    precision: PrecisionConfig = field(default_factory=PrecisionConfig)
    normalization: NormalizationConfig = field(default_factory=NormalizationConfig)
    evaluation: EvaluationConfig = field(default_factory=EvaluationConfig)
    distributed: DistributedConfig = field(default_factory=DistributedConfig)
    profile: str = ""            # informational: the profile/file it was loaded from

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, data: Any, source: str = "<dict>", given: Mapping[str, str] | None = None,
                  base: Mapping[str, str] | None = None) -> CuGROConfig:
        """Build and validate. `given`: the dotted keys this source sets, each with where (a file, "override"),
        judged by `ineffective_keys` (None: the keys of `data` whose value differs from the default); `base`:
        the keys set by what `given` is applied on top of (named in a refusal)."""
        config = build_dataclass(cls, data, source)
        validate(config, source)
        if given is None:
            given = dict.fromkeys(_changed_keys(config, data), source)
        ineffective_keys(config, given, base)
        return config

    @classmethod
    def from_record(cls, data: Any, source: str) -> CuGROConfig:
        """A stored config (a checkpoint's manifest): what a run trained with, not a setting, so its keys are not
        judged for effect (a checkpoint written before `ineffective_keys` existed still loads)."""
        return cls.from_dict(data, source, given={})

    def replace(self, **overrides: Any) -> CuGROConfig:
        """A copy with dotted-key overrides, e.g. `replace(**{"critic.steps": 10})`; validated, and a key whose
        value it changes is refused where another key overrides it."""
        current = _flat(self.to_dict())
        changed = {key: "override" for key, value in overrides.items() if current.get(key, _UNSET) != value}
        return self.overridden(overrides, changed)

    def overridden(self, overrides: Mapping[str, Any], given: Mapping[str, str],
                   base: Mapping[str, str] | None = None) -> CuGROConfig:
        """A copy with dotted-key `overrides`; `given` and `base` as in `from_dict`."""
        data = self.to_dict()
        for key, value in overrides.items():
            node = data
            parts = key.split(".")
            for part in parts[:-1]:
                if not isinstance(node.get(part), dict):
                    raise ConfigError(f"override: unknown key '{key}'")
                node = node[part]
            if parts[-1] not in node:
                raise ConfigError(f"override: unknown key '{key}'")
            node[parts[-1]] = value
        return CuGROConfig.from_dict(data, "override", given, base)


# --------------------------------------------------------------------------------------------
# Building and validation


def _check(ok: bool, source: str, key: str, message: str) -> None:
    if not ok:
        raise ConfigError(f"{source}: '{key}' {message}")


def validate(c: CuGROConfig, source: str = "config") -> None:
    """Range checks; raises ConfigError naming the dotted key."""
    from cugro_ros.core.tasks import MAX_TASKS

    # a slot per task in every one-hot and a critic head each: 1e8 would allocate until the memory ran out
    _check(1 <= c.max_tasks <= MAX_TASKS, source, "max_tasks", f"must be in [1, {MAX_TASKS}]")
    _check(c.torch_threads >= 0, source, "torch_threads", "must be >= 0")
    _check(c.device == "cpu" or c.device.startswith("cuda"), source, "device",
           f"must be 'cpu' or 'cuda[:N]', got {c.device!r}")
    _check(c.log_every >= 1, source, "log_every", "must be >= 1")
    _check(0 <= c.diffusion.beta_min < c.diffusion.beta_max, source, "diffusion.beta_min",
           "must satisfy 0 <= beta_min < beta_max")
    for name in ("behavior", "state"):
        g: GenerativeConfig = getattr(c, name)
        _check(len(g.net.widths) >= 1 and all(d >= 1 for d in g.net.widths), source, f"{name}.net.widths",
               "must be a non-empty list of positive widths")
        _check(g.net.embed_dim >= 1, source, f"{name}.net.embed_dim", "must be >= 1")
        _check(g.net.fourier_features >= 2 and g.net.fourier_features % 2 == 0, source,
               f"{name}.net.fourier_features", "must be an even number >= 2")
        _check(g.net.fourier_scale > 0, source, f"{name}.net.fourier_scale", "must be > 0")
        _check(g.lr > 0, source, f"{name}.lr", "must be > 0")
        _check(g.batch_size >= 1, source, f"{name}.batch_size", "must be >= 1")
        _check(g.steps >= 0, source, f"{name}.steps", "must be >= 0")
        _check(g.epochs is None or g.epochs > 0, source, f"{name}.epochs", "must be > 0 or null")
        _check(g.grad_clip >= 0, source, f"{name}.grad_clip", "must be >= 0 (0 = off)")
        _check(0 <= g.ema < 1, source, f"{name}.ema", "must be in [0, 1) (0 = off)")
        _check(g.newest_first_epochs >= 0, source, f"{name}.newest_first_epochs", "must be >= 0 (0 = off)")
    _check(0 <= c.behavior.condition_dropout < 1, source, "behavior.condition_dropout", "must be in [0, 1) (0 = off)")
    k = c.critic
    _check(k.hidden_dim >= 1, source, "critic.hidden_dim", "must be >= 1")
    _check(k.num_layers >= 1, source, "critic.num_layers", "must be >= 1")
    _check(k.lr > 0, source, "critic.lr", "must be > 0")
    _check(k.batch_size >= 1, source, "critic.batch_size", "must be >= 1")
    _check(k.steps >= 0, source, "critic.steps", "must be >= 0")
    _check(k.epochs is None or k.epochs > 0, source, "critic.epochs", "must be > 0 or null")
    _check(k.warm_steps is None or k.warm_steps >= 0, source, "critic.warm_steps", "must be >= 0 or null")
    _check(k.pseudo_batch_size is None or k.pseudo_batch_size >= 1, source, "critic.pseudo_batch_size",
           "must be >= 1 or null")
    _check(k.distill_lambda >= 0, source, "critic.distill_lambda", "must be >= 0")
    _check(0 <= k.gamma < 1, source, "critic.gamma", "must be in [0, 1)")
    _check(k.std_floor > 0, source, "critic.std_floor", "must be > 0")
    _check(k.value_iterations >= 1, source, "critic.value_iterations", "must be >= 1 (1 = Monte-Carlo only)")
    _check(k.grad_clip >= 0, source, "critic.grad_clip", "must be >= 0 (0 = off)")
    from cugro_ros.core.diffusion.samplers import SOLVERS

    r = c.replay
    _check(r.pseudo_ratio > 0, source, "replay.pseudo_ratio", "must be > 0")
    _check(r.solver in SOLVERS, source, "replay.solver", f"must be one of {sorted(SOLVERS)}, got {r.solver!r}")
    _check(r.steps >= 1, source, "replay.steps", "must be >= 1")
    _check(r.batch_size >= 1, source, "replay.batch_size", "must be >= 1")
    _check(r.noise_std > 0, source, "replay.noise_std", "must be > 0")
    o = c.one_pass
    _check(len(o.hidden) >= 1 and all(h >= 1 for h in o.hidden), source, "one_pass.hidden",
           "must be a non-empty list of positive widths")
    _check(o.features >= 1, source, "one_pass.features", "must be >= 1")
    _check(o.lr > 0, source, "one_pass.lr", "must be > 0")
    _check(o.batch_size >= 1, source, "one_pass.batch_size", "must be >= 1")
    _check(o.steps >= 0, source, "one_pass.steps", "must be >= 0")
    _check(o.epochs is None or o.epochs > 0, source, "one_pass.epochs", "must be > 0 or null")
    _check(o.kappa > 0, source, "one_pass.kappa", "must be > 0")
    _check(o.grad_clip >= 0, source, "one_pass.grad_clip", "must be >= 0 (0 = off)")
    a = c.acting
    _check(a.candidates in CANDIDATE_SOURCES, source, "acting.candidates",
           f"must be one of {list(CANDIDATE_SOURCES)}, got {a.candidates!r}")
    _check(a.candidates != "iqn" or o.enabled, source, "acting.candidates",
           "is 'iqn', which needs the one-pass model: set one_pass.enabled: true (it is trained with the behavior "
           "model)")
    _check(a.solver in SOLVERS, source, "acting.solver", f"must be one of {sorted(SOLVERS)}, got {a.solver!r}")
    _check(a.steps >= 1, source, "acting.steps", "must be >= 1")
    _check(a.num_candidates >= 1, source, "acting.num_candidates", "must be >= 1")
    _check(a.alpha >= 0, source, "acting.alpha", "must be >= 0")
    _check(1 <= a.num_selected <= a.num_candidates, source, "acting.num_selected",
           f"must be in [1, acting.num_candidates={a.num_candidates}]")
    _check(0 <= a.shared_candidates <= a.num_candidates, source, "acting.shared_candidates",
           f"must be in [0, acting.num_candidates={a.num_candidates}] (0 = off)")
    _check(a.shared_candidates == 0 or (c.behavior.task_conditioned and c.behavior.condition_dropout > 0),
           source, "acting.shared_candidates", "needs a behaviour model with a shared mu(a | s): "
           "behavior.task_conditioned: true and behavior.condition_dropout > 0 when it was trained")
    _check(a.shared_candidates == 0 or a.candidates == "diffusion", source, "acting.shared_candidates",
           "applies to the diffusion candidates only (acting.candidates: diffusion)")
    from cugro_ros.core.precision import PRECISIONS

    for name, value in dataclasses.asdict(c.precision).items():
        _check(value in PRECISIONS, source, f"precision.{name}", f"must be one of {list(PRECISIONS)}, got {value!r}")
    _check(c.normalization.policy_frame in POLICY_FRAMES, source, "normalization.policy_frame",
           f"must be one of {list(POLICY_FRAMES)}, got {c.normalization.policy_frame!r}")
    e = c.evaluation
    _check(e.episodes >= 1, source, "evaluation.episodes", "must be >= 1")
    _check(e.seed >= 0, source, "evaluation.seed", "must be >= 0 (episode e is reset with seed + e)")
    d = c.distributed
    _check(d.batch_mode in BATCH_MODES, source, "distributed.batch_mode",
           f"must be one of {list(BATCH_MODES)}, got {d.batch_mode!r}")
    _check(d.lr_scaling in LR_SCALINGS, source, "distributed.lr_scaling",
           f"must be one of {list(LR_SCALINGS)}, got {d.lr_scaling!r}")
    _check(d.backend in BACKENDS, source, "distributed.backend", f"must be one of {list(BACKENDS)}, got {d.backend!r}")
    _check(d.timeout_s > 0, source, "distributed.timeout_s", "must be > 0")


# --------------------------------------------------------------------------------------------
# Keys that another key overrides

_UNSET = object()


@dataclass(frozen=True)
class MootKey:
    """`key` has no effect while `when(config)` holds, because of `by` (None: on this model, ever); a value
    equal to `off` asks for nothing and is accepted."""

    key: str
    by: str | None
    when: Callable[[CuGROConfig], bool]
    why: str          # what `by` does instead, and what to change to use `key`
    off: Any = _UNSET


def _always(c: CuGROConfig) -> bool:
    return True


def _moot_keys() -> tuple[MootKey, ...]:
    # One-pass first: with the model off its steps/epochs pair is moot whichever sizes the phase.
    one_pass = tuple(MootKey(f"one_pass.{f.name}", "one_pass.enabled", lambda c: not c.one_pass.enabled,
                             "trains no one-pass model; set one_pass.enabled=true to train it")
                     for f in dataclasses.fields(OnePassConfig) if f.name != "enabled")
    steps = tuple(MootKey(f"{name}.steps", f"{name}.epochs", lambda c, n=name: getattr(c, n).epochs is not None,
                          f"sizes the phase; set {name}.epochs=null to use steps")
                  for name in ("behavior", "state", "critic", "one_pass"))
    model_options = (
        MootKey("state.newest_first_epochs", None, _always, "it is a behavior-model option", 0.0),
        MootKey("state.condition_dropout", None, _always, "it is a behavior-model option", 0.0),
        MootKey("state.task_conditioned", None, _always,
                "it is a behavior-model option (the state model is always conditioned on the task)", False),
        MootKey("behavior.train_on_final_task", None, _always,
                "it is a state-model option (the behavior model is trained on every task)", True),
    )
    relations = (
        MootKey("behavior.condition_dropout", "behavior.task_conditioned", lambda c: not c.behavior.task_conditioned,
                "learns mu(a | s), which has no task one-hot to drop; set behavior.task_conditioned=true to use it",
                0.0),
        MootKey("critic.pseudo_batch_size", "critic.distill_lambda", lambda c: c.critic.distill_lambda == 0,
                "trains the critic on no distillation pairs; set critic.distill_lambda > 0 to use them", None),
        MootKey("distributed.lr_scaling", "distributed.batch_mode", lambda c: c.distributed.batch_mode == "global",
                "keeps every batch_size the global batch, so the learning rate never scales; set "
                "distributed.batch_mode=per_rank to scale it", "none"),
    ) + tuple(MootKey(f"acting.{name}", "acting.candidates",
                      lambda c: c.acting.candidates == "iqn" and c.critic.value_iterations == 1,
                      "draws the candidates in one pass of the one-pass model, no ODE (and critic.value_iterations=1 "
                      "plans no state values with it); set acting.candidates=diffusion to use it")
              for name in ("steps", "solver"))
    return one_pass + steps + model_options + relations


MOOT_KEYS = _moot_keys()


def ineffective_keys(config: CuGROConfig, given: Mapping[str, str], base: Mapping[str, str] | None = None) -> None:
    """Refuse a key that `given` sets (dotted key -> where: a file, "override") while another key overrides
    it: ConfigError naming both keys, their values and where each was set. A key set only in `base` (what
    `given` is applied on top of) is not judged again, so a later source may supersede it: an override
    `behavior.epochs=200` over a file's `behavior.steps` sizes the phase as it says, but an override
    `behavior.steps=2500` over a file's `behavior.epochs` is refused unless it also sets `behavior.epochs=null`."""
    base = base or {}
    values = _flat(config.to_dict())
    for moot in MOOT_KEYS:
        if moot.key not in given or values[moot.key] == moot.off or not moot.when(config):
            continue
        setting = f"{moot.key}={_show(values[moot.key])}"
        if moot.by is None:
            raise ConfigError(f"{given[moot.key]}: {setting} has no effect: {moot.why}")
        origin = given.get(moot.by) or base.get(moot.by) or _default_origin(config, moot.by, values[moot.by])
        raise ConfigError(f"{given[moot.key]}: {setting} has no effect: {moot.by}={_show(values[moot.by])} "
                          f"({origin}) {moot.why}")


def _default_origin(config: CuGROConfig, key: str, value: Any) -> str:
    if _flat(CuGROConfig().to_dict())[key] == value:
        return "the default"
    return f"profile '{config.profile}'" if config.profile else "the base config"


def _flat(data: Any, prefix: str = "") -> dict[str, Any]:
    """A nested mapping as dotted leaf keys: {"critic": {"steps": 5}} -> {"critic.steps": 5}."""
    if not isinstance(data, dict):
        return {prefix: data} if prefix else {}
    out: dict[str, Any] = {}
    for key, value in data.items():
        out.update(_flat(value, f"{prefix}.{key}" if prefix else str(key)))
    return out


def _changed_keys(config: CuGROConfig, data: Any) -> list[str]:
    """The dotted keys of `data` whose value in `config` differs from the default (a full dict, e.g.
    `to_dict()`, names every key: only a changed one was chosen)."""
    values, defaults = _flat(config.to_dict()), _flat(CuGROConfig().to_dict())
    return [key for key in _flat(data) if key in values and values[key] != defaults[key]]


def _show(value: Any) -> str:
    """A value as YAML writes it: null, true, 120, 0.0003, iqn."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


# --------------------------------------------------------------------------------------------
# Files and profiles


def load_config(name_or_path: str | os.PathLike = "cpu", overrides: dict[str, Any] | None = None) -> CuGROConfig:
    """Load a profile or YAML file; `overrides` are dotted keys applied after loading. A key the file or the
    overrides set that another key overrides is refused (`ineffective_keys`)."""
    import yaml

    path = find_profile("learner", name_or_path)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from exc
    if isinstance(data, dict):
        data = dict(data)
        data.setdefault("profile", path.stem.removeprefix("learner_"))
    written = dict.fromkeys(_flat(data), str(path))     # every key the file writes, default values included
    config = CuGROConfig.from_dict(data, str(path), written)
    if not overrides:
        return config
    return config.overridden(overrides, dict.fromkeys(overrides, "override"), written)
