"""Every node's parameter spec by executable (`NODE_PARAMETERS`, core/parameter_spec.py), and the docs'
tables generated from them: one table per node in docs/interfaces.md, between markers
(`cugro parameter-tables --docs docs/interfaces.md` rewrites them; a test fails when one is stale).
ROS-free: `cugro pipeline` reads the specs to judge a profile before any node starts.
A test checks that each spec equals what its node declares.
"""

from __future__ import annotations

from cugro_ros.core.parameter_spec import markdown_table
from cugro_ros.runs.learner_setup import LearnerParams
from cugro_ros.runs.lockstep_collection import CollectorParams
from cugro_ros.runs.policy_serving import PolicyParams
from cugro_ros.runs.recorder_setup import RecorderParams
from cugro_ros.runs.robot_recorder import RobotRecorderParams
from cugro_ros.runs.simulator_setup import SimulatorParams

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
