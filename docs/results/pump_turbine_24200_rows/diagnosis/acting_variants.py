"""One checkpoint on every task it knows under five acting settings, 10 episodes from seed 20000:
the default SfBC choice, the behaviour model alone (one candidate), 4 uniform picks of 32 (alpha 0),
the arg-max of 32 (one draw of softmax(1e6 Q): the arg-max unless two Q lie within about 1e-5; `cugro
evaluate --deterministic` takes it exactly, with other random draws after it), the mean of 32.
`cugro evaluate --candidates/--num-selected/--alpha` does each one.

    python acting_variants.py CHECKPOINT [OUT.json]
"""
import json
import sys

from cugro_ros.core.cugro.evaluation import evaluate_checkpoint

path = sys.argv[1]
variants = {"default": {}, "bc_1sample": dict(num_candidates=1, num_selected=1),
            "alpha0": dict(alpha=0.0), "argmax": dict(num_selected=1, alpha=1e6),
            "bc_mean32": dict(num_candidates=32, num_selected=32, alpha=0.0)}
out = {}
for name, acting in variants.items():
    r = evaluate_checkpoint(path, 10, 20000, None, **acting)
    out[name] = [round(s, 3) for s in r["scores"]]
    print(f"{name:12s}", " ".join(f"{s:6.3f}" for s in r["scores"]), flush=True)
if len(sys.argv) > 2:
    json.dump(out, open(sys.argv[2], "w"), indent=1)
