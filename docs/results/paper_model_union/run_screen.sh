#!/bin/bash
# worker: the paper's mu(a | s) on the union of HalfCheetah-Vel tasks 0-2 (real rows), 7031 steps (24 epochs
# of 75k rows at batch 256, the cugro_paper rows' budget), scored with the 48-epoch oracle's task-2 critic.
# jobs "SEED VARIANTS CANDIDATES" popped from runs/diag/paper_union.txt
cd /work/main && . .venv/bin/activate
export OMP_NUM_THREADS=1
while true; do
  job=$(flock runs/queue.lock bash -c 'j=$(head -n 1 runs/diag/paper_union.txt); [ -n "$j" ] && sed -i 1d runs/diag/paper_union.txt; echo "$j"')
  [ -z "$job" ] && break
  set -- $job
  tag=$(echo $2 | tr , _)_c$(echo $3 | tr , _)
  echo "$(date +%H:%M:%S) start $job" >> runs/logs/paper_union.log
  python benchmarks/bench_behavior_union.py runs/quality/halfcheetah_vel_b48/collect_0/seed_$1/oracle/task_02 \
    --datasets runs/quality/halfcheetah_vel/collect_0/datasets --variants $2 --steps 7031 --eval-at 7031 \
    --episodes 20 --candidates $3 --json runs/diag/paper_union/seed_$1_$tag.json > runs/diag/paper_union/seed_$1_$tag.log 2>&1
  echo "$(date +%H:%M:%S) end $job rc=$?" >> runs/logs/paper_union.log
done
