#!/usr/bin/env bash
# Is the pump-turbine task 0 (0.87-0.90 after its own phase, 0.95-0.97 in the oracle's last row) short of
# training?  Finetune at task 0 alone:  budget_task0.sh NAME SEED [KEY=VALUE...]  (results: budget_task0.txt)
cd "$(dirname "$0")/../../../.."; . scripts/setup.sh >/dev/null 2>&1; export OMP_NUM_THREADS=1 ROS_DOMAIN_ID=77 ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
name=$1; seed=$2; shift 2; sets=(); for kv in "$@"; do sets+=(--set "$kv"); done
out=runs/diag/pt_budget/$name.s$seed
cugro train --method finetune --out $out --config cpu --set seed=$seed --set behavior.epochs=24 --set state.steps=3000 --set critic.steps=4000 "${sets[@]}" --quiet --no-tensorboard runs/quality/pump_turbine_24k/collect_0/datasets/task000_pump_turbine.mcap
cugro evaluate $out/task_00 --episodes 10 --seed 20000
