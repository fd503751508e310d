#!/bin/bash
# Diagnostic: continue a HalfCheetah-Vel cugro run (48 epochs + behavior.distill) from its task_02 checkpoint
# through task 3 with a variant's settings (the copied manifests are patched to them), then evaluate task_03
# (20 episodes, seed 20000).   usage: continue_task3.sh NAME SEED [KEY=VALUE ...]
cd /work/main && . .venv/bin/activate
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST OMP_NUM_THREADS=1
name=$1; seed=$2; shift 2
src=runs/quality/hc_distill/collect_0/seed_$seed/cugro
D=runs/diag/pos3/$name/seed_$seed
rm -rf $D; mkdir -p $D; cp -r $src/task_00 $src/task_01 $src/task_02 $D/
sets=""
for kv in "$@"; do sets="$sets --set $kv"; done
python - $D "$@" <<'PY'
import json, sys, pathlib
d = pathlib.Path(sys.argv[1])
for t in ("task_00", "task_01", "task_02"):
    p = d / t / "manifest.json"; m = json.loads(p.read_text())
    for kv in sys.argv[2:]:
        k, v = kv.split("=", 1); node = m["config"]; *path, last = k.split(".")
        for x in path: node = node[x]
        node[last] = json.loads(v)
    p.write_text(json.dumps(m, indent=1))
PY
DS=runs/quality/halfcheetah_vel/collect_0/datasets
python -m cugro_ros.cli train $DS/task00{0,1,2,3}_halfcheetah_vel.mcap \
  --out $D --config cpu --set seed=$seed --set behavior.epochs=48 --set state.steps=3000 --set critic.steps=4000 \
  --set behavior.distill=true --set evaluation.episodes=20 --set evaluation.seed=20000 $sets --final --quiet --no-tensorboard \
  > $D/train.log 2>&1 || { echo "train failed" >> $D/train.log; exit 1; }
python -m cugro_ros.cli evaluate $D/task_03 --episodes 20 --seed 20000 --json $D/eval.json > $D/eval.txt 2>&1
