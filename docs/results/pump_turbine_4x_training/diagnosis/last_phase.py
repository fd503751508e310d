"""Redo a cugro run's last task's relabel and critic phases under critic variants, with the run's own
behaviour model of that task: which critic settings keep the old tasks' heads through the last phase.

    python last_phase.py RUN/cugro/task_02 RUN/cugro/task_03 DATASET_OF_TASK_3 OUT.json NAME:KEY=VALUE,... ...

The replay phase (pseudo states from task_02's state model) runs once with the run's phase seeds; the
behaviour model is task_03's (a variant that sets a `behavior.*` key retrains it from task_02's); then
each variant copies that learner, relabels and trains the critic with its overrides (`base:` for none,
which reproduces the run's task_03 critic) and is scored on every task, 10 episodes from seed 20000 (the
entry's evaluation); its checkpoint is written to OUT.NAME (score it elsewhere with
`cugro evaluate OUT.NAME --episodes 20 --seed S`).
"""
import copy
import json
import os
import sys

from cugro_ros.core.cugro.checkpoint import load_into, read_manifest, read_weights, write_checkpoint
from cugro_ros.core.cugro.learner import CuGROLearner
from cugro_ros.core.cugro.policy import CuGROPolicy
from cugro_ros.core.cugro.records import TaskProgress
from cugro_ros.core.data.dataset_reader import read_dataset
from cugro_ros.core.evaluation.episodes import evaluate_policy
from cugro_ros.core.profiles import parse_override

old_path, new_path, data_path, out_path = sys.argv[1:5]
variants = {}
for arg in sys.argv[5:]:
    name, _, sets = arg.partition(":")
    variants[name] = dict(parse_override(kv) for kv in sets.split(",") if kv)


class StopBeforeBehavior(Exception):
    pass


def stop_after_state(_learner, progress):
    if progress.phases_done[-1] == "state":
        raise StopBeforeBehavior


learner, _ = CuGROLearner.from_checkpoint(old_path)
dataset = read_dataset(data_path)
progress = TaskProgress(learner.num_tasks)
try:
    learner.learn_task(dataset, final=True, progress=progress, on_phase=stop_after_state)
except StopBeforeBehavior:
    pass
behavior0 = copy.deepcopy(learner.behavior)   # task_02's: a variant that sets a behavior.* key retrains it
load_into(learner.behavior, read_weights(new_path, read_manifest(new_path), "behavior"), f"{new_path}/behavior.pt")
progress.phases_done.append("behavior")

critic0, history0, config0 = copy.deepcopy(learner.critic), list(learner.history), learner.config
out = json.load(open(out_path)) if os.path.exists(out_path) else {}
for name, overrides in variants.items():
    # the learner holds a log stream, so copy what the two phases change: the critic, history, config, progress
    learner.critic, learner.history = copy.deepcopy(critic0), list(history0)
    learner.config = config0.replace(**overrides)
    prog = copy.deepcopy(progress)
    retrain = any(key.startswith("behavior.") for key in overrides)
    if retrain:
        learner.behavior, behavior_run = copy.deepcopy(behavior0), learner.behavior
        prog.phases_done.remove("behavior")
    learner.learn_task(dataset, final=True, progress=prog)
    # the variant's checkpoint beside OUT.json, to score on other evaluation seeds later
    write_checkpoint(f"{os.path.splitext(out_path)[0]}.{name}", learner.manifest(), learner.weights())
    scores = evaluate_policy(CuGROPolicy(learner), 10, 20000)["scores"]
    out[name] = {"overrides": overrides, "scores": [round(s, 3) for s in scores],
                 "critic_loss": prog.phases["critic"]["critic_fit"]["final_loss"]}
    print(f"{name:14s}", " ".join(f"{s:6.3f}" for s in scores), flush=True)
    json.dump(out, open(out_path, "w"), indent=1)
    if retrain:
        learner.behavior = behavior_run
