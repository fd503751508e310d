"""Redo a cugro run's critic from task START+1 on under config overrides, keeping the run's own behaviour
models: which critic settings keep the old tasks' heads through several later phases.

    python critic_chain.py RUN/cugro START DATASETS_DIR OUT EPISODES SEED KEY=VALUE ...

From RUN/task_START, each later task K runs replay and the state model again with the run's phase seeds
(they reproduce the run's, as in ../../pump_turbine_4x_training/diagnosis/last_phase.py), takes RUN/task_K's
behaviour model, then relabels and trains the critic under the overrides; OUT/task_K is written after each
task (a killed chain resumes from the newest), and the last is scored on every task (EPISODES from SEED),
written to OUT/scores_SEED.json. No overrides is the run itself, redone: the check that the chain is faithful.
"""
import json
import pathlib
import sys

from cugro_ros.core.cugro.checkpoint import load_into, read_manifest, read_weights, write_checkpoint
from cugro_ros.core.cugro.learner import CuGROLearner
from cugro_ros.core.cugro.policy import CuGROPolicy
from cugro_ros.core.cugro.records import TaskProgress
from cugro_ros.core.data.dataset_reader import read_dataset
from cugro_ros.core.evaluation.episodes import evaluate_policy
from cugro_ros.core.profiles import parse_override

run, start = pathlib.Path(sys.argv[1]), int(sys.argv[2])
data_dir, out = pathlib.Path(sys.argv[3]), pathlib.Path(sys.argv[4])
episodes, seed = int(sys.argv[5]), int(sys.argv[6])
overrides = dict(parse_override(kv) for kv in sys.argv[7:])
files = sorted(data_dir.glob("task*.mcap"))


class StopBeforeBehavior(Exception):
    pass


def stop_after_state(_learner, progress):
    if progress.phases_done[-1] == "state":
        raise StopBeforeBehavior


done = sorted(out.glob("task_*"))
learner, _ = CuGROLearner.from_checkpoint(str(done[-1]) if done else str(run / f"task_{start:02d}"))
learner.config = learner.config.replace(**overrides)
while learner.num_tasks < len(files):
    k = learner.num_tasks
    dataset = read_dataset(str(files[k]))
    progress = TaskProgress(k)
    try:
        learner.learn_task(dataset, final=k == len(files) - 1, progress=progress, on_phase=stop_after_state)
    except StopBeforeBehavior:
        pass
    theirs = str(run / f"task_{k:02d}")
    load_into(learner.behavior, read_weights(theirs, read_manifest(theirs), "behavior"), f"{theirs}/behavior.pt")
    progress.phases_done.append("behavior")
    learner.learn_task(dataset, final=k == len(files) - 1, progress=progress)
    write_checkpoint(str(out / f"task_{k:02d}"), learner.manifest(), learner.weights())
    print(f"task {k} done", flush=True)
scores = evaluate_policy(CuGROPolicy(learner), episodes, seed)["scores"]
print("scores", " ".join(f"{s:.3f}" for s in scores), flush=True)
json.dump({"run": str(run), "start": start, "overrides": overrides, "episodes": episodes, "seed": seed,
           "scores": scores}, open(out / f"scores_{seed}.json", "w"), indent=1)
