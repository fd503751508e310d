"""`cugro train` with a fault injected on rank 1, for test_distributed.py (run by torchrun, not by pytest).

    python -m torch.distributed.run --nproc_per_node 2 ... test/dist_fault_worker.py FAULT [cugro train args]

FAULT says what rank 1 does when it reaches the behavior phase of task 1 (after the phase checkpoint
of replay and state was written):

    raise        raises RuntimeError (a crash: the job must fail and name rank 1)
    raise-once   the same, on the first attempt only (TORCHELASTIC_RESTART_COUNT 0): a restarted job resumes
    hang         sleeps (a rank that stops answering: the others' collectives must time out)
"""

from __future__ import annotations

import os
import sys
import time

FAULT_RANK = 1
FAULT_TASK = 1


def install(fault: str) -> None:
    from cugro_ros.core.cugro.learner import CuGROLearner

    original = CuGROLearner._train_behavior

    def faulty(self, dataset, progress, stats):
        first_attempt = os.environ.get("TORCHELASTIC_RESTART_COUNT", "0") == "0"
        if self.dist.rank == FAULT_RANK and progress.position == FAULT_TASK:
            if fault == "raise" or (fault == "raise-once" and first_attempt):
                raise RuntimeError(f"injected fault on rank {FAULT_RANK} in task {FAULT_TASK}")
            if fault == "hang":
                time.sleep(3600)
        return original(self, dataset, progress, stats)

    CuGROLearner._train_behavior = faulty


if __name__ == "__main__":
    if len(sys.argv) < 2 or sys.argv[1] not in ("raise", "raise-once", "hang"):
        sys.exit(f"usage: {sys.argv[0]} raise|raise-once|hang [cugro train arguments]")
    install(sys.argv[1])
    from cugro_ros.cli import main

    sys.exit(main(["train", *sys.argv[2:]]))
