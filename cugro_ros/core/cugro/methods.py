"""CuGRO and the paper's comparisons as settings of one code path (`learner.CuGROLearner`).

Each method says where the replayed data of old tasks comes from and how the critic keeps its old
heads:

| method     | old-task states             | old-task actions     | old critic heads              |
|------------|-----------------------------|----------------------|-------------------------------|
| cugro      | state model p(s | k)        | behavior model mu    | distilled: Q_old^k labels     |
| no_distill | state model p(s | k)        | behavior model mu    | not trained (lambda = 0)      |
| noise      | N(0, noise_std^2), clipped  | behavior model mu    | distilled: Q_old^k labels     |
| oracle     | real (old datasets)         | real                 | fitted to real MC returns     |
| finetune   | none                        | none                 | not trained                   |
| multitask  | all datasets at once, trained from scratch in one stage (real MC returns for all heads) |

`cugro_paper` is `cugro` with the paper's unconditioned behavior model mu(a | s) whatever the profile
says (`behavior.task_conditioned: false`), so that one benchmark shows the paper's model beside ours
(the `cpu` profile's mu(a | s, k), a departure from the paper). A method's `config_overrides` are
applied by `configure`, which every learner calls on its config.

Noise states are drawn in task k's normalised space and denormalised with task k's normaliser, so
they cover the same box as task k's real states. `oracle` and `multitask` need the old datasets,
given explicitly to `learn_task(..., old_datasets=...)` / `learn_joint(...)`.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Method:
    name: str
    state_source: str | None   # "generated" | "noise" | "real" | None (no replay)
    distill: bool              # old heads trained on replayed pairs (labels: old critic, or real returns)
    joint: bool = False        # multitask: one stage over all datasets
    doc: str = ""
    config_overrides: tuple[tuple[str, object], ...] = ()   # dotted config keys this method fixes

    def configure(self, config):
        """`config` with this method's overrides (idempotent; the config itself when there are none)."""
        if not self.config_overrides:
            return config
        current = config.to_dict()

        def value(key: str):
            node = current
            for part in key.split("."):
                node = node[part]
            return node

        changes = {k: v for k, v in self.config_overrides if value(k) != v}
        return config.replace(**changes) if changes else config

    @property
    def replays(self) -> bool:
        return self.state_source is not None

    @property
    def needs_state_model(self) -> bool:
        """Only generated replay draws states from p(s | k); the others never train it."""
        return self.state_source == "generated"

    @property
    def needs_old_datasets(self) -> bool:
        return self.state_source == "real" or self.joint

    @property
    def labels_from_old_critic(self) -> bool:
        return self.distill and self.state_source in ("generated", "noise")

    @property
    def unused_config(self) -> tuple[str, ...]:
        """Config sections this method never reads: changing them does not change what it learns, so a
        run may resume its checkpoints under other values (a baseline is not retrained because the
        replay sampler's steps moved). Noise replay still draws pseudo actions with `replay.*`; `distill`
        acts on generated rows only."""
        unused = () if self.needs_state_model else ("state",)
        if self.state_source in (None, "real"):
            unused += ("replay", "behavior.distill", "state.distill")
        return unused


METHODS: dict[str, Method] = {
    m.name: m
    for m in (
        Method("cugro", "generated", True, doc="dual generative replay + critic distillation (the paper)"),
        Method("cugro_paper", "generated", True, doc="cugro with the paper's behavior model mu(a | s)",
               config_overrides=(("behavior.task_conditioned", False),)),
        Method("no_distill", "generated", False, doc="ablation: generative replay, no critic distillation"),
        Method("noise", "noise", True, doc="replay Gaussian-noise states (baseline)"),
        Method("oracle", "real", True, doc="replay the real old data (upper bound)"),
        Method("finetune", None, False, doc="no replay at all (lower bound: forgetting)"),
        Method("multitask", "real", True, joint=True, doc="train once on all real datasets (upper bound)"),
    )
}
ALIASES = {"cugro-paper": "cugro_paper",
           "no-distill": "no_distill", "none": "finetune", "fine-tune": "finetune", "multi-task": "multitask"}


def get_method(name: str) -> Method:
    key = ALIASES.get(name, name)
    try:
        return METHODS[key]
    except KeyError:
        raise ValueError(f"unknown method '{name}'; known: {', '.join(METHODS)}") from None


def parse_methods(text: str) -> list[Method]:
    """`cugro,oracle,finetune` -> the Method objects, in order, without duplicates."""
    out: list[Method] = []
    for part in text.split(","):
        part = part.strip()
        if part:
            m = get_method(part)
            if m not in out:
                out.append(m)
    if not out:
        raise ValueError("no methods given")
    return out
