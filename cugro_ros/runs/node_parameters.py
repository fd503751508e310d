"""Every node's parameter spec by executable (`NODE_PARAMETERS`, core/parameter_spec.py), and the docs'
tables generated from them: one table per node in docs/interfaces.md, between markers
(`cugro parameter-tables --docs docs/interfaces.md` rewrites them; a test fails when one is stale).
ROS-free: `cugro pipeline` reads the specs to judge a profile before any node starts.

The recorder's spec is declared here, as data, until its node declares from it (ros/parameters.py) and the
spec moves beside its other non-ROS parts; a test checks that each spec equals what its node declares.
"""

from __future__ import annotations

import dataclasses

from cugro_ros.core.data.mcap_writer import COMPRESSIONS
from cugro_ros.core.parameter_spec import markdown_table, param
from cugro_ros.runs.learner_setup import LearnerParams
from cugro_ros.runs.lockstep_collection import CollectorParams
from cugro_ros.runs.policy_serving import PolicyParams
from cugro_ros.runs.robot_recorder import RobotRecorderParams
from cugro_ros.runs.simulator_setup import SimulatorParams
from cugro_ros.runs.topology import DATASET_TOPIC, TASK_TOPIC, TRANSITION_TOPIC


@dataclasses.dataclass(frozen=True)
class RecorderParams:
    output_dir: str = param("datasets", "directory for the dataset files; created if missing, must be writable")
    file_pattern: str = param("task{index:03d}_{family}_{stamp}.mcap", "file name per task; fields {index} {family} "
                              "{env_id} {stamp} (YYYYmmdd-HHMMSS); an existing name gets a _N suffix")
    compression: str = param("zstd", "chunk compression: " + " | ".join(COMPRESSIONS), choices=COMPRESSIONS)
    chunk_transitions: int = param(1000, "messages per MCAP chunk: the most a killed recorder loses",
                                   bounds=(1, 10**7))
    flush_period_s: float = param(1.0, "the open chunk is written at least this often (bounds loss in time)",
                                  bounds=(0.01, 3600.0))
    drain_timeout_s: float = param(2.0, "after a task switch, how long the old file waits for its late transitions",
                                   bounds=(0.0, 3600.0))
    queue_depth: int = param(10000, "KEEP_LAST depth of the RELIABLE transition subscription", bounds=(1, 10**6),
                             read_only=True)
    max_pending: int = param(100000, "transitions kept while no task message has arrived yet (oldest dropped "
                             "beyond)", bounds=(0, 10**8), read_only=True)
    task_topic: str = param(TASK_TOPIC, "task spec topic (std_msgs/String JSON, latched)", read_only=True)
    transition_topic: str = param(TRANSITION_TOPIC, "transition topic (labelled std_msgs/Float64MultiArray)",
                                  read_only=True)
    returns_topic: str = param("collector/done", "JSON report with task, behavior_return, random_return (the "
                               "collector's ~/done)", read_only=True)
    finish_on_report: bool = param(True, "a report on returns_topic ends its task: the task's file is finished and "
                                   "announced once it holds the report's `transitions` (or after drain_timeout_s), "
                                   "so the last task of a sequence is announced without stopping the recorder")
    dataset_topic: str = param(DATASET_TOPIC, "latched announcement of each finished dataset file (JSON)",
                               read_only=True)
    diagnostics_period_s: float = param(1.0, "seconds between /diagnostics reports", bounds=(0.01, 3600.0),
                                        read_only=True)


# Each executable's parameters, in the order of docs/interfaces.md.
NODE_PARAMETERS: dict[str, type] = {"simulator": SimulatorParams, "collector": CollectorParams,
                                    "recorder": RecorderParams, "learner": LearnerParams, "policy": PolicyParams,
                                    "robot_recorder": RobotRecorderParams}
DOCS_PAGE = "docs/interfaces.md"


def _markers(executable: str) -> tuple[str, str]:
    return (f"<!-- parameters:{executable}:begin (generated from the node's parameter spec: cugro parameter-tables "
            f"--docs {DOCS_PAGE}) -->", f"<!-- parameters:{executable}:end -->")


def parameter_tables(text: str) -> str:
    """`text` (a Markdown page) with each node's marked block holding the table of its spec; ValueError when a
    node's markers are missing."""
    for executable, spec in NODE_PARAMETERS.items():
        begin, end = _markers(executable)
        start, stop = text.find(begin), text.find(end)
        if start < 0 or stop < start:
            raise ValueError(f"no '{begin}' ... '{end}' block for the {executable} node's parameters")
        text = text[:start + len(begin)] + "\n" + markdown_table(spec) + "\n" + text[stop:]
    return text
