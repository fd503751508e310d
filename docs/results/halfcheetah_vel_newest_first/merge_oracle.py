"""Put the oracle run with `behavior.newest_first_epochs` (the same recipe as the cugro entries) beside each seed's
cugro entry, in place of the distillation runs' oracle that `../halfcheetah_vel_pseudo_ratio05/merge_baselines.py` put
there.   python merge_oracle.py RUN_ROOT SEED=ORACLE_RESULTS...
(RUN_ROOT/collect_0/seed_S/results.json gets the oracle entry of ORACLE_RESULTS, a results.json of an
`--methods oracle` run; the datasets and the whole learner config must be the same as the cugro run's)"""
import json
import pathlib
import sys

from cugro_ros.core.files import read_json

root = pathlib.Path(sys.argv[1])
for arg in sys.argv[2:]:
    seed, _, source = arg.partition("=")
    target = root / "collect_0" / f"seed_{seed}" / "results.json"
    doc = json.loads(target.read_text())
    oracle = read_json(source)   # a results.json, or the archive's results.json.gz
    for key in ("datasets", "config", "evaluation"):
        if oracle[key] != doc[key]:
            raise SystemExit(f"seed {seed}: {source} differs from {target} in {key!r}")
    doc["methods"]["oracle"] = oracle["methods"]["oracle"]
    target.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"seed {seed}: oracle {doc['methods']['oracle']['final_average']:.3f} from {source}")
