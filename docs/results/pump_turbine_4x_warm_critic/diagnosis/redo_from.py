"""Continue a cugro run from checkpoint START (RUN/cugro/task_NN) under config overrides, learning every later
task again (OUT/task_MM after each; a killed run resumes from the newest), then score every task
(EPISODES from SEED, OUT/scores_SEED.json).

    python redo_from.py START DATASETS_DIR OUT EPISODES SEED KEY=VALUE ...
"""
import json
import pathlib
import sys

from cugro_ros.core.cugro.checkpoint import write_checkpoint
from cugro_ros.core.cugro.learner import CuGROLearner
from cugro_ros.core.cugro.policy import CuGROPolicy
from cugro_ros.core.data.dataset_reader import read_dataset
from cugro_ros.core.evaluation.episodes import evaluate_policy
from cugro_ros.core.profiles import parse_override

start, data_dir, out = sys.argv[1], pathlib.Path(sys.argv[2]), pathlib.Path(sys.argv[3])
episodes, seed = int(sys.argv[4]), int(sys.argv[5])
overrides = dict(parse_override(kv) for kv in sys.argv[6:])
files = sorted(data_dir.glob("task*.mcap"))
done = sorted(out.glob("task_*"))
learner, _ = CuGROLearner.from_checkpoint(str(done[-1]) if done else start)
learner.config = learner.config.replace(**overrides)
while learner.num_tasks < len(files):
    k = learner.num_tasks
    learner.learn_task(read_dataset(str(files[k])), final=k == len(files) - 1)
    write_checkpoint(str(out / f"task_{k:02d}"), learner.manifest(), learner.weights())
    print(f"task {k} learned", flush=True)
scores = evaluate_policy(CuGROPolicy(learner), episodes, seed)["scores"]
print("scores", " ".join(f"{s:.3f}" for s in scores), flush=True)
json.dump({"start": start, "overrides": overrides, "episodes": episodes, "seed": seed, "scores": scores},
          open(out / f"scores_{seed}.json", "w"), indent=1)
