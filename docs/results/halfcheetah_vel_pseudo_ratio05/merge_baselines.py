"""Put the oracle and finetune entries of the distillation runs (same datasets, learner seeds, settings;
they never read `replay.*`) beside each seed's new cugro entry, so that `benchmark-continual --aggregate-only`
aggregates the three methods.   python merge_baselines.py RUN_ROOT SEED...
(RUN_ROOT/collect_0/seed_S/results.json gets the entries of docs/results/halfcheetah_vel_behavior_distill/seed_S,
stored there as results.json.gz)"""
import json
import pathlib
import sys

from cugro_ros.core.files import read_json

root = pathlib.Path(sys.argv[1])
for seed in sys.argv[2:]:
    new = root / "collect_0" / f"seed_{seed}" / "results.json"
    doc = json.loads(new.read_text())
    base_file = pathlib.Path(f"docs/results/halfcheetah_vel_behavior_distill/seed_{seed}/results.json")
    base = read_json(base_file)   # results.json.gz in the archive
    if [d["path"] for d in base["datasets"]] != [d["path"] for d in doc["datasets"]] or \
            [d["behavior_return"] for d in base["datasets"]] != [d["behavior_return"] for d in doc["datasets"]]:
        raise SystemExit(f"seed {seed}: the datasets differ from the distillation runs'")
    for method in ("oracle", "finetune"):
        doc["methods"][method] = base["methods"][method]
    new.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"seed {seed}: {sorted(doc['methods'])}")
