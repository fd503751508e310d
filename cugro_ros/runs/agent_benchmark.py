"""Online agents compared on one gymnasium environment at equal environment steps, over seeds
(the GAC reproduction of seed 001: GAC with an IQN and an AIQN actor against TD3 and SAC).

    run_benchmark("LunarLanderContinuous-v3", ["gac_iqn", "gac_aiqn", "td3", "sac"], seeds=[0, 1, 2],
                  steps=30_000, out="docs/results/gac_lunarlander")

Each (agent, seed) trains through the suite's AgentLoop (uniform warm-up, then one update per step)
and is evaluated every `eval_every` steps by `eval_episodes` deterministic episodes on a separate
env (episode e reset with seed 10_000 + e, the same for every agent). Every finished run is written
at once to OUT/runs/<agent>_seed<S>.json (a rerun skips it); OUT/benchmark.json gathers the curves
with their mean, min and max over seeds, and OUT/curves.png plots them. Hyperparameters are the
collection profile's (`--profile`, config/collect_<name>.yaml: its `sac`, `td3`, `gac` sections), with
`overrides` ({"gac.exploration": "ou"}) on top.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from cugro_ros.core.evaluation.aggregate import stats
from cugro_ros.core.files import write_json_atomic
from cugro_ros.core.simulation import Transition

# agent names of this benchmark -> (agent kind, overrides on top of the profile's)
AGENT_VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "gac_iqn": ("gac", {"actor": "iqn"}), "gac_aiqn": ("gac", {"actor": "aiqn"}),
    "td3": ("td3", {}), "sac": ("sac", {})}
EVAL_SEED = 10_000


def evaluate(env, agent, episodes: int) -> float:
    returns = []
    for e in range(episodes):
        obs, _ = env.reset(seed=EVAL_SEED + e)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(agent.act(np.asarray(obs, np.float64), deterministic=True))
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return float(np.mean(returns))


def make_benchmark_env(env_id: str):
    """A gymnasium env id, or FAMILY:INDEX for the suite's reference task INDEX of FAMILY (its reward and
    horizon, e.g. halfcheetah_vel:4)."""
    import gymnasium as gym

    from cugro_ros.core.tasks import known_families, make_env, reference_tasks

    family, sep, index = env_id.partition(":")
    if not sep or family not in known_families():
        try:
            env = gym.make(env_id)
        except gym.error.Error as exc:   # NameNotFound, VersionNotFound, a missing extra (box2d)...
            raise ValueError(f"--env {env_id!r}: {exc}") from None
        if not isinstance(env.action_space, gym.spaces.Box):
            env.close()
            raise ValueError(f"--env {env_id!r}: the agents need a Box (continuous) action space, "
                             f"it has {env.action_space}")
        return env
    specs = reference_tasks(family)
    if not index.isdigit() or int(index) >= len(specs):
        raise ValueError(f"{env_id!r}: {family} has reference tasks 0..{len(specs) - 1}")
    return make_env(specs[int(index)])


def train_run(env_id: str, name: str, config: Any, seed: int, steps: int, warmup: int, eval_every: int,
              eval_episodes: int, log: Callable[[str], None] = print) -> dict[str, Any]:
    import torch

    from cugro_ros.core.agents import AgentLoop, make_agent

    torch.set_num_threads(1)
    kind = AGENT_VARIANTS[name][0]
    env, eval_env = make_benchmark_env(env_id), make_benchmark_env(env_id)
    low, high = env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    agent = make_agent(kind, obs_dim, act_dim, low, high, config, seed=seed)
    loop = AgentLoop(agent, obs_dim, act_dim, low, high, warmup_steps=warmup, batch_size=config.batch_size,
                     seed=seed, capacity=steps)
    obs, _ = env.reset(seed=seed)
    episode, step_in_episode, total = 0, 0, 0.0
    curve: list[list[float]] = []
    t0 = time.perf_counter()
    for step in range(1, steps + 1):
        action = loop.act(np.asarray(obs, np.float64))
        next_obs, reward, terminated, truncated, _ = env.step(action)
        total += float(reward)
        loop.observe(Transition(step - 1, episode, step_in_episode, np.asarray(obs, np.float64), action, float(reward),
                                np.asarray(next_obs, np.float64), bool(terminated), bool(truncated), total))
        obs, step_in_episode = next_obs, step_in_episode + 1
        if terminated or truncated:
            obs, _ = env.reset()
            episode, step_in_episode, total = episode + 1, 0, 0.0
        if step % eval_every == 0:
            curve.append([step, evaluate(eval_env, agent, eval_episodes)])
            log(f"  {name} seed {seed}: step {step}: evaluation return {curve[-1][1]:.1f} "
                f"({time.perf_counter() - t0:.0f} s)")
    env.close()
    eval_env.close()
    return {"agent": name, "kind": kind, "seed": seed, "curve": curve,
            **run_settings(env_id, config, steps, warmup, eval_every, eval_episodes),
            "wall_s": round(time.perf_counter() - t0, 1)}


def run_settings(env_id: str, config: Any, steps: int, warmup: int, eval_every: int,
                 eval_episodes: int) -> dict[str, Any]:
    """What a run document records of how it was made; a stored run is reused only when all of it matches
    (one made before the settings were recorded is trained again)."""
    return {"env": env_id, "steps": steps, "warmup": warmup, "eval_every": eval_every, "eval_episodes": eval_episodes,
            "hyperparameters": {k: list(v) if isinstance(v, tuple) else v for k, v in vars(config).items()}}


def run_benchmark(env_id: str, agents: list[str], seeds: list[int], steps: int, out: str | os.PathLike,
                  profile: str = "cpu", warmup: int = 5_000, eval_every: int = 5_000, eval_episodes: int = 5,
                  overrides: dict[str, Any] | None = None, log: Callable[[str], None] = print) -> dict[str, Any]:
    from cugro_ros.core.agents import make_config
    from cugro_ros.runs.collect import load_profile

    unknown = sorted(set(agents) - set(AGENT_VARIANTS))
    if unknown:
        raise ValueError(f"unknown agent(s) {unknown}; known: {sorted(AGENT_VARIANTS)}")
    if min(steps, eval_every, eval_episodes) < 1 or warmup < 0 or not seeds:
        raise ValueError("steps, eval_every, eval_episodes must be >= 1, warmup >= 0, and at least one seed given")
    make_benchmark_env(env_id).close()    # an unknown env or task index fails before any training
    collect = load_profile(profile)
    sections = {kind: dict(getattr(collect, kind)) for kind, _ in AGENT_VARIANTS.values()}
    for key, value in (overrides or {}).items():
        kind, _, name = key.partition(".")
        if kind not in sections or not name:
            raise ValueError(f"--set {key}: expected KIND.KEY with KIND one of {sorted(sections)}")
        sections[kind][name] = value
    # Every config built (and so checked) before any training; a section only an override names, too.
    configs = {}
    for name in agents:
        kind, variant = AGENT_VARIANTS[name]
        configs[name] = make_config(kind, {**sections[kind], **variant}, where=f"{name} hyperparameters")
    for kind in {key.partition(".")[0] for key in overrides or {}}:
        make_config(kind, sections[kind], where=f"{kind} hyperparameters")
    out = Path(out)
    runs: dict[str, list[dict[str, Any]]] = {}
    for name in agents:
        wanted = run_settings(env_id, configs[name], steps, warmup, eval_every, eval_episodes)
        for seed in seeds:
            path = out / "runs" / f"{name}_seed{seed}.json"
            doc = json.loads(path.read_text()) if path.exists() else None
            if doc is None or any(doc.get(key) != value for key, value in wanted.items()):
                log(f"[{env_id}] {name} seed {seed}: training {steps} steps")
                doc = train_run(env_id, name, configs[name], seed, steps, warmup, eval_every, eval_episodes, log)
                write_json_atomic(path, doc)
            runs.setdefault(name, []).append(doc)
    summary = {}
    for name, docs in runs.items():
        values = np.array([[v for _, v in d["curve"]] for d in docs])
        summary[name] = {"steps": [s for s, _ in docs[0]["curve"]], "mean": values.mean(0).tolist(),
                         "min": values.min(0).tolist(), "max": values.max(0).tolist(),
                         "final": stats(values[:, -1].tolist()),
                         # one evaluation of a few episodes swings widely: the last two, averaged per run
                         "late": stats(values[:, -2:].mean(1).tolist()),
                         "wall_s": [d["wall_s"] for d in docs]}
    document = {"env": env_id, "steps": steps, "seeds": seeds, "profile": profile, "overrides": overrides or {},
                "warmup": warmup,
                "eval_every": eval_every, "eval_episodes": eval_episodes, "agents": summary,
                "runs": {name: docs for name, docs in runs.items()}}
    write_json_atomic(out / "benchmark.json", document)
    plot(document, out / "curves.png")
    return document


def plot(document: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for name, s in document["agents"].items():
        line, = ax.plot(s["steps"], s["mean"], label=name)
        ax.fill_between(s["steps"], s["min"], s["max"], color=line.get_color(), alpha=0.2)
    ax.set_xlabel("environment steps")
    ax.set_ylabel(f"evaluation return ({document['eval_episodes']} episodes)")
    ax.set_title(f"{document['env']}: mean and min-max over seeds {document['seeds']}", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def markdown_table(document: dict[str, Any]) -> str:
    lines = ["| agent | final evaluation return | mean of the last two evaluations | wall time per run (s) |",
             "|---|---|---|---|"]
    for name, s in document["agents"].items():
        late = s.get("late", s["final"])
        lines.append(f"| {name} | {s['final']['mean']:.1f} +- {s['final']['std'] or 0.0:.1f} | "
                     f"{late['mean']:.1f} +- {late['std'] or 0.0:.1f} | {np.mean(s['wall_s']):.0f} |")
    lines.append(f"(mean +- std over seeds {document['seeds']}; {document['eval_episodes']} deterministic episodes "
                 f"per evaluation, every {document['eval_every']} steps)")
    return "\n".join(lines)
