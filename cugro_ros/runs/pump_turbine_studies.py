"""The thesis's studies on the blow-out plant (seed 002, Sec. 3.6 and Ch. 4), as experiments over seeds.

    run_study("algorithms", out="runs/pt/algorithms", seeds=[0, 1, 2], episodes=600)

A study is a list of experiments (an agent, its hyperparameter overrides, the set-up); each runs for
every seed. Every finished run is written at once to OUT/runs/<experiment>_seed<S>.json (a rerun
skips it: a killed study resumes), then OUT/study.json gathers them: per experiment the runs, the
mean and spread of the best 15-episode average and of the episodes to each Table 6 threshold (with
how many seeds reached it), and the learnable parameters of its networks. The PNGs are
runs/pump_turbine_study_plots.py's, the Markdown tables runs/pump_turbine_study_tables.py's. Every run's
trained policy is also run on the unseen initial heights and guide-vane openings of Tables 19-20 (six deterministic
episodes; the `validation` study is the thesis's pair, DQN D1.11 and PPO C1.5).

Names follow the thesis's experiment names where one exists (D1.11, C4.6, ...).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cugro_ros.core.evaluation.aggregate import stats
from cugro_ros.core.files import write_json_atomic
from cugro_ros.core.pump_turbine.plant import PlantParams
from cugro_ros.core.pump_turbine.training import THRESHOLDS, band_held, evaluate, threshold_returns, train, variant_of

VALIDATION_HEIGHTS = (0.16, 0.4, 0.65)        # Table 19
VALIDATION_OPENINGS = (0.006, 0.014, 0.034)   # Table 20


@dataclass(frozen=True)
class Experiment:
    name: str
    agent: str
    overrides: dict[str, Any] = field(default_factory=dict)
    variant: str | None = None
    sample_time: float = 1.0
    axis: float | None = None          # the x value of the study's summary plot (parameters, learning rate...)
    label: str = ""

    @property
    def set_up(self) -> str:
        return self.variant or variant_of(self.agent)


def _q1(n: int) -> dict[str, Any]:
    return {"layout": "q1", "width": n}


def _q2(n: int) -> dict[str, Any]:
    return {"layout": "q2", "width": n}


def _ac(n: int) -> dict[str, Any]:
    return {"actor_width": n, "critic_width": n}


def learnable_parameters(e: Experiment) -> int:
    """The experiment's networks' parameters as the thesis counts them (the critic for value-based
    agents, the actor for actor-critic ones: Figs. 19-21's x axis)."""
    from cugro_ros.core.agents.networks import mlp
    from cugro_ros.core.pump_turbine.agents.on_policy import GaussianActor
    from cugro_ros.core.pump_turbine.agents.value_based import QCritic1, count_parameters

    o = e.overrides
    if e.agent in ("dqn", "q_learning", "sarsa"):
        n = o.get("width", 32)
        return count_parameters(QCritic1(2, 1, n) if o.get("layout", "q2") == "q1" else mlp(2, 2, (n, n)))
    return count_parameters(GaussianActor(3 if e.set_up == "extended" else 2, 2 if e.set_up == "extended" else 1,
                                          o.get("actor_width", 32)))


def studies() -> dict[str, list[Experiment]]:
    """Every study, as the thesis's tables define its experiments (Tables 8-18, 21)."""
    q1_widths = (64, 32, 16, 8, 4, 2, 1)                     # NN1.1 .. NN1.7 (N_c2)
    q2_widths = (256, 128, 64, 32, 16, 8, 4, 2)              # NN2.1 .. NN2.8
    ac_widths = (256, 128, 64, 48, 32, 24, 16, 8, 4, 2)      # NN3.1 .. NN3.10
    network = (
        [Experiment(f"D1.{i + 1}", "dqn", _q1(n), label=f"q1 NN1.{i + 1}") for i, n in enumerate(q1_widths)]
        + [Experiment(f"D1.{i + 8}", "dqn", _q2(n), label=f"q2 NN2.{i + 1}") for i, n in enumerate(q2_widths)]
        + [Experiment(f"C1.{i + 1}", "ppo", _ac(n), label=f"NN3.{i + 1}") for i, n in enumerate(ac_widths)])
    lr_q1 = (1e-1, 5e-2, 1e-2, 5e-3, 1e-3, 5e-4, 1e-4, 5e-5, 1e-5)                       # Table 11
    lr_q2 = (1e-1, 5e-2, 1e-2, 5e-3, 2.5e-3, 1e-3, 7.5e-4, 5e-4, 1e-4, 5e-5, 1e-5)       # Table 12
    lr_grid = (1e-5, 1e-4, 1e-3, 1e-2, 1e-1)                                           # Table 13
    epsilons = (1.0, 0.9, 0.7, 0.5, 0.3, 0.1, 0.01)                                     # Table 14
    entropy = (0.0, 0.01, 0.05, 0.1, 0.15, 0.2, 0.5, 0.7, 0.9)                          # Table 15
    decays = (5e-3, 1e-3, 5e-4, 1e-4, 7.5e-5, 5e-5, 1e-5)                              # Table 16
    hyper = (
        [Experiment(f"D2.{i + 1}", "dqn", {**_q1(8), "lr": lr}, axis=lr, label="q1 lr") for i, lr in enumerate(lr_q1)]
        + [Experiment(f"D2.{i + 10}", "dqn", {**_q2(32), "lr": lr}, axis=lr, label="q2 lr")
           for i, lr in enumerate(lr_q2)]
        + [Experiment(f"C2.{5 * i + j + 1}", "ppo", {**_ac(32), "actor_lr": a, "critic_lr": c}, axis=c,
                      label=f"actor lr {a:g}") for i, a in enumerate(lr_grid) for j, c in enumerate(lr_grid)]
        + [Experiment(f"D3.{i + 1}", "dqn", {**_q2(32), "epsilon": e}, axis=e, label="epsilon")
           for i, e in enumerate(epsilons)]
        + [Experiment(f"C3.{i + 1}", "ppo", {**_ac(32), "entropy_weight": w}, axis=w, label="entropy weight")
           for i, w in enumerate(entropy)]
        + [Experiment(f"D3.{i + 8}", "dqn", {**_q2(32), "epsilon_decay": d}, axis=d, label="epsilon decay")
           for i, d in enumerate(decays)])
    algorithms = (                                                                       # Tables 17-18
        [Experiment("D4.1", "q_learning", {**_q1(8), "lr": 1e-4}),
         Experiment("D4.2", "q_learning", {**_q2(32), "lr": 1e-4}),
         Experiment("D4.3", "sarsa", {**_q1(8), "lr": 1e-3}), Experiment("D4.4", "sarsa", {**_q2(32), "lr": 1e-4}),
         Experiment("D4.5", "dqn", {**_q1(8), "lr": 1e-3}), Experiment("D4.6", "dqn", {**_q2(32), "lr": 1e-3}),
         Experiment("C4.1", "ac", {**_ac(256), "actor_lr": 1e-3, "critic_lr": 1e-3}),
         Experiment("C4.2", "ac", {**_ac(32), "actor_lr": 1e-3, "critic_lr": 1e-3}),
         Experiment("C4.3", "trpo", {**_ac(256), "critic_lr": 1e-4}),
         Experiment("C4.4", "trpo", {**_ac(32), "critic_lr": 1e-4}),
         Experiment("C4.5", "ppo", {**_ac(256), "actor_lr": 1e-3, "critic_lr": 1e-4}),
         Experiment("C4.6", "ppo", {**_ac(32), "actor_lr": 1e-3, "critic_lr": 1e-4}),
         # ours, not the thesis's: the PPO that learns within our episode budget (critic lr 1e-3,
         # advantages normalised per rollout, entropy weight 1 %)
         Experiment("C4.6-ours", "ppo", {**_ac(32), "actor_lr": 1e-3, "critic_lr": 1e-3,
                                         "normalize_advantages": True, "entropy_weight": 0.01},
                    label="ours: critic lr 1e-3, normalised advantages, entropy 1 %")])
    matlab = matlab_differences()
    validation = [Experiment("D1.11", "dqn", _q2(32)), Experiment("C1.5", "ppo", _ac(32))]
    extended = [Experiment("C5.1", "ppo", _ac(256), variant="extended", sample_time=0.25),       # Table 21
                # ours: C4.6-ours's settings on the extended set-up (the thesis: its parameters "would have
                # to be adapted for the extended use case")
                Experiment("C5.1-ours", "ppo", {**_ac(256), "critic_lr": 1e-3, "normalize_advantages": True,
                                                "entropy_weight": 0.01}, variant="extended", sample_time=0.25,
                           label="ours: critic lr 1e-3, normalised advantages, entropy 1 %")]
    return {"network": network, "hyper": hyper, "algorithms": algorithms, "validation": validation,
            "extended": extended, "matlab": matlab}


# The thesis's PPO (Table 18, C4.6: NN3.5, actor 1e-3, critic 1e-4, entropy weight 10 %) as the base of
# the `matlab` study, which changes one difference from MATLAB's PPO at a time (issue 49).
THESIS_PPO = {**_ac(32), "actor_lr": 1e-3, "critic_lr": 1e-4, "entropy_weight": 0.1}
MATLAB_EPISODE = {"update_at_episode_end": True}      # rlPPOAgent: an experience sequence ends with its episode
MATLAB_STD = {"std_units": "action"}                  # rlContinuousGaussianActor: std in the action's units
MATLAB_INIT = {"init": "glorot"}                      # fullyConnectedLayer: Glorot weights, zero biases
THESIS_CLIP = {"mean_path": "linear"}                 # Sec. 3.1: unbounded actions, clipped by the environment


def matlab_differences() -> list[Experiment]:
    """The `matlab` study: the thesis's PPO (M0 = C4.6) and one difference from MATLAB's agent or the
    thesis's set-up at a time (M1-M5), then those that helped together (M6-M7), TRPO and AC at M6's
    settings (M8-M9, Figs. 31-32), M6 at Fig. 18's sample time (M10) and, ours, with a faster critic (M11)."""
    return [
        Experiment("M0", "ppo", THESIS_PPO, label="C4.6: the thesis's settings, our defaults"),
        Experiment("M1", "ppo", {**THESIS_PPO, **MATLAB_EPISODE}, label="+ update at each episode's end"),
        Experiment("M2", "ppo", {**THESIS_PPO, **MATLAB_STD}, label="+ std in % air"),
        Experiment("M3", "ppo", {**THESIS_PPO, **MATLAB_INIT}, label="+ Glorot init, zero biases"),
        Experiment("M4", "ppo", THESIS_PPO, sample_time=0.25, label="+ sample time 0.25 s"),
        Experiment("M5", "ppo", {**THESIS_PPO, **THESIS_CLIP}, label="+ unbounded mean, clipped by the env"),
        Experiment("M6", "ppo", {**THESIS_PPO, **MATLAB_EPISODE, **THESIS_CLIP},
                   label="+ episode end + unbounded mean"),
        Experiment("M7", "ppo", {**THESIS_PPO, **MATLAB_EPISODE, **MATLAB_INIT, **THESIS_CLIP},
                   label="+ episode end + Glorot + unbounded mean"),
        # Figs. 31-32 at M6's settings (every seed learns there): TRPO (C4.4) and AC (C4.2, which already
        # updates at each episode's end)
        Experiment("M8", "trpo", {**_ac(32), "critic_lr": 1e-4, "entropy_weight": 0.1, **MATLAB_EPISODE,
                                  **THESIS_CLIP}, label="TRPO (C4.4) at M6's settings"),
        Experiment("M9", "ac", {**_ac(32), "actor_lr": 1e-3, "critic_lr": 1e-3, "entropy_weight": 0.1,
                                **THESIS_CLIP}, label="AC (C4.2) at M6's settings"),
        Experiment("M10", "ppo", {**THESIS_PPO, **MATLAB_EPISODE, **THESIS_CLIP}, sample_time=0.25,
                   label="M6 at 0.25 s (Fig. 18)"),
        # ours, not the thesis's: M6 with the critic at 1e-3 (the learning-rate grid's every-seed region)
        Experiment("M11", "ppo", {**THESIS_PPO, **MATLAB_EPISODE, **THESIS_CLIP, "critic_lr": 1e-3},
                   label="ours: M6 with critic lr 1e-3"),
    ]


def summarise(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Best 15-episode average and episodes to each threshold over the seeds (unreached runs counted apart),
    each as core.evaluation.aggregate.stats gives it (mean, std, 95 % interval, n)."""
    out: dict[str, Any] = {"best_average": stats([r["best_average"] for r in runs]), "episodes_to": {}}
    for p in THRESHOLDS:
        key = f"{int(round(p * 100))}"
        reached = [r["episodes_to"][key] for r in runs if r["episodes_to"][key] is not None]
        out["episodes_to"][key] = {**stats(reached), "reached": len(reached), "of": len(runs)}
    return out


def _run_one(args: tuple) -> dict[str, Any]:
    """One (experiment, seed) run in a worker process (one torch thread)."""
    experiment, seed, episodes, path, validate = args
    import torch

    torch.set_num_threads(1)
    result = train(experiment.agent, episodes, seed=seed, overrides=experiment.overrides,
                   variant=experiment.variant, sample_time=experiment.sample_time)
    doc = {"experiment": experiment.name, **result.to_dict()}
    if validate:      # Tables 19-20: the trained policy on initial heights and openings it never saw
        # the trained set-up itself, deterministic (Fig. 15's level and air over time)
        doc["nominal"] = _brief(evaluate(result.agent, experiment.set_up, sample_time=experiment.sample_time))
        doc["validation"] = {
            "heights": {f"{h}": _brief(evaluate(result.agent, experiment.set_up, h_init=h,
                                                 sample_time=experiment.sample_time))
                        for h in VALIDATION_HEIGHTS},
            "openings": {f"{g}": _brief(evaluate(result.agent, experiment.set_up, guide_vane=g,
                                                 sample_time=experiment.sample_time))
                         for g in VALIDATION_OPENINGS}}
    write_json_atomic(path, doc)
    return doc


def run_study(name: str, out: str | os.PathLike, seeds: list[int], episodes: int,
              only: list[str] | None = None, jobs: int = 1, log: Callable[[str], None] = print,
              continuous_episodes: int | None = None) -> dict[str, Any]:
    """Run study `name` (resuming from OUT/runs/), write OUT/study.json and the plots; returns the document.
    `episodes` per run, `continuous_episodes` (default: the same) for the continuous and extended set-ups."""
    all_studies = studies()
    if name not in all_studies:
        raise ValueError(f"unknown study {name!r}; known: {sorted(all_studies)}")
    experiments = [e for e in all_studies[name] if not only or e.name in only]
    if only and len(experiments) != len(set(only)):
        known = [e.name for e in all_studies[name]]
        raise ValueError(f"study {name}: unknown experiment(s) {sorted(set(only) - set(known))}; known: {known}")
    out = Path(out)
    budget = {e.name: episodes if e.set_up == "discrete" else (continuous_episodes or episodes) for e in experiments}
    todo, done = [], {}
    for e in experiments:
        for s in seeds:
            path = out / "runs" / f"{e.name}_seed{s}.json"
            if path.exists():
                doc = json.loads(path.read_text())
                if len(doc["returns"]) == budget[e.name]:
                    done[(e.name, s)] = doc
                    continue
            todo.append((e, s, budget[e.name], path, e.set_up != "extended"))
    log(f"[study {name}] {len(experiments)} experiment(s) x {len(seeds)} seed(s), {sorted(set(budget.values()))} "
        f"episodes per run: "
        f"{len(done)} done, {len(todo)} to run ({jobs} job(s))")
    if jobs > 1 and len(todo) > 1:
        import multiprocessing

        with multiprocessing.get_context("spawn").Pool(jobs) as pool:
            for doc in pool.imap_unordered(_run_one, todo):
                done[(doc["experiment"], doc["seed"])] = doc
                log(_line(doc))
    else:
        for item in todo:
            doc = _run_one(item)
            done[(doc["experiment"], doc["seed"])] = doc
            log(_line(doc))
    document: dict[str, Any] = {"study": name, "episodes": budget, "seeds": seeds,
                                "thresholds": {v: _percent_keys(threshold_returns(v))
                                               for v in ("discrete", "continuous")},
                                "experiments": {}}
    for e in experiments:
        runs = [done[(e.name, s)] for s in seeds]
        document["experiments"][e.name] = {
            "agent": e.agent, "set_up": e.set_up, "overrides": e.overrides, "sample_time": e.sample_time,
            "label": e.label, "axis": e.axis, "learnable_parameters": learnable_parameters(e),
            "summary": summarise(runs), "runs": [{k: v for k, v in r.items() if k != "experiment"} for r in runs]}
        if e.sample_time != 1.0:   # returns scale with the samples per episode: the levels this experiment met
            document["experiments"][e.name]["thresholds"] = _percent_keys(
                threshold_returns(e.set_up, PlantParams().replace(sample_time=e.sample_time)))
        if all("validation" in r for r in runs):
            document["experiments"][e.name]["validation"] = validation_summary(runs)
    write_json_atomic(out / "study.json", document)
    from cugro_ros.runs.pump_turbine_study_plots import plot_study  # matplotlib only here

    plot_study(document, out)
    return document


def _percent_keys(levels: dict[float, float]) -> dict[str, float]:
    """{0.95: x} -> {"95": x rounded}: the thresholds as study.json stores them."""
    return {f"{int(round(p * 100))}": round(x, 3) for p, x in levels.items()}


def _line(doc: dict[str, Any]) -> str:
    reached = ", ".join(f"{k} %: {v if v is not None else '-'}" for k, v in doc["episodes_to"].items())
    return (f"  {doc['experiment']} seed {doc['seed']}: best 15-episode average {doc['best_average']:.2f}, "
            f"episodes to {reached} ({doc['wall_s']:.0f} s)")


def validation_summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Per unseen set-up: the return over seeds and how many seeds held the level in the band."""
    out: dict[str, Any] = {}
    for kind in ("heights", "openings"):
        for key in runs[0]["validation"][kind]:
            rows = [r["validation"][kind][key] for r in runs]
            held = sum(band_held(x["heights"])[0] for x in rows)      # recomputed from the stored trajectory
            out[f"{kind[:-1]} {key}"] = {"return": stats([x["return"] for x in rows]), "held_band": held,
                                         "of": len(rows)}
    return out


def _brief(ev: dict[str, Any]) -> dict[str, Any]:
    return {"return": ev["return"], "held_band": ev["held_band"], "reached_band_at_s": ev["reached_band_at_s"],
            "heights": [round(h, 4) for h in ev["heights"]], "air": [round(a, 3) for a in ev["air"]]}
