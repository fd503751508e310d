#!/bin/bash
# Diagnostic only: three more levers for cugro on learner seed 0 of the x4w recipe (docs/pump_turbine.md,
# after the entry's table), each scored on 20 episodes from seed 30000 after task 3. Run from the repository
# root with the environment of scripts/setup.sh; ROOT is scratch.
#   1. the recipe's cugro, seed 0, up to its task_00 (then stopped; task 0 scores 0.964 on 30000, as the
#      component swap's "both of task 0"), 2. and 3. continued from that task_00 by redo_from.py,
#   4. the whole sequence again with the state model at the cpu profile's 12000 steps (task 0 included).
set -e
ROOT=${ROOT:-runs/quality/ptscreen}
DATA=runs/quality/pump_turbine_24k/collect_0/datasets
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST OMP_NUM_THREADS=1
RECIPE=(--family pump_turbine --tasks 4 --datasets $DATA --config cpu --set behavior.epochs=96
        --set critic.steps=16000 --set critic.warm_steps=4000 --set behavior.distill=true
        --episodes 20 --eval-seed 30000 --seeds 0 --methods cugro --no-tensorboard --quiet)
# NAME KEY=VALUE...: continue the base run's task_00 into $ROOT/NAME under the overrides
redo() {
  mkdir -p "$ROOT/$1"
  python docs/results/pump_turbine_x4w/diagnosis/redo_from.py \
    $ROOT/base/collect_0/seed_0/cugro/task_00 $DATA "$ROOT/$1" 20 30000 "${@:2}"
}
case $1 in
  base)     ROS_DOMAIN_ID=70 python -m cugro_ros.cli benchmark-continual "${RECIPE[@]}" --set state.steps=3000 \
              --out $ROOT/base ;;   # stop it once $ROOT/base/collect_0/seed_0/cugro/task_00 exists
  ratio2)   ROS_DOMAIN_ID=71 redo ratio2 replay.pseudo_ratio=2.0 ;;
  statedistill) ROS_DOMAIN_ID=72 redo statedistill state.distill=true ;;
  state12k) ROS_DOMAIN_ID=74 python -m cugro_ros.cli benchmark-continual "${RECIPE[@]}" --set state.steps=12000 \
              --out $ROOT/state12k ;;
  *) echo "usage: screen_s0.sh base|ratio2|statedistill|state12k" >&2; exit 2 ;;
esac
