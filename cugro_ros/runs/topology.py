"""The pipeline's nodes, once: `cugro pipeline` (ros/coordinator.py), the pipeline profiles
(runs/pipeline_profile.py) and launch/continual.launch.py all read this table.

Adding a node: its file under ros/nodes/, its entry point in setup.py, a row here, its docs.
"""

from __future__ import annotations

import re
from dataclasses import dataclass


@dataclass(frozen=True)
class NodeSpec:
    key: str                                  # unique: log file name, the coordinator's handle
    executable: str                           # install/cugro_ros/lib/cugro_ros/<executable>
    name: str                                 # the node's name
    namespace: str = ""                       # "" or e.g. "eval": /eval/<name> (under the pipeline's namespace)
    # (from, to), as `-r from:=to`; a `to` starting with "/" is a name at the pipeline's root (/checkpoint,
    # or /robot1/checkpoint in a pipeline namespaced robot1)
    remaps: tuple[tuple[str, str], ...] = ()
    publishes_clock: bool = False             # it is the clock (/clock): never given use_sim_time
    # Parameters `cugro pipeline` sets to paths in its run directory ({checkpoints}, {datasets}); under
    # launch the profile's own (relative) values stay.
    run_dir_params: tuple[tuple[str, str], ...] = ()
    # `cugro pipeline` stops the nodes with SIGINT in stop groups, lowest first: the producers, then the
    # recorder (it finishes its file), then the rest. It starts the `starts_last` node (the one that
    # begins the sequence) once the others are up.
    stop_group: int = 2
    starts_last: bool = False

    @property
    def section(self) -> tuple[str, ...]:
        """Its section in a ROS parameter file: (namespace, name) or (name,)."""
        return (self.namespace, self.name) if self.namespace else (self.name,)


# In start order: the consumers first (learner, the evaluation policy and simulator, the recorder),
# so that nothing the producers send is missed; stopped in the reverse order.
NODES: tuple[NodeSpec, ...] = (
    NodeSpec("learner", "learner", "learner",
             run_dir_params=(("checkpoint_dir", "{checkpoints}"), ("dataset_roots", "['{datasets}']"))),
    NodeSpec("policy", "policy", "policy", namespace="eval", remaps=(("checkpoint", "/checkpoint"),),
             run_dir_params=(("checkpoint_roots", "['{checkpoints}']"),)),
    NodeSpec("eval_simulator", "simulator", "simulator", namespace="eval", publishes_clock=True),
    NodeSpec("recorder", "recorder", "recorder", run_dir_params=(("output_dir", "{datasets}"),), stop_group=1),
    NodeSpec("simulator", "simulator", "simulator", stop_group=0, publishes_clock=True),
    NodeSpec("collector", "collector", "collector", stop_group=0, starts_last=True),
)
NODE_SECTIONS = {node.key: node.section for node in NODES}


def stop_groups() -> list[list[NodeSpec]]:
    """The nodes in the order `cugro pipeline` stops them, grouped (a group is interrupted together)."""
    return [[n for n in NODES if n.stop_group == g] for g in sorted({n.stop_group for n in NODES})]


# Topic names, relative so that `--ros-args -r __ns:=/robot1` and remapping work (docs/interfaces.md); the
# nodes use them as ros/common.py re-exports them, node parameter specs (runs/) as their defaults.
TASK_TOPIC = "task"                # std_msgs/String, JSON TaskSpec, latched
OBS_TOPIC = "observation"          # std_msgs/Float64MultiArray, one per step
ACTION_TOPIC = "action"            # std_msgs/Float64MultiArray commands (ros2_control convention)
TRANSITION_TOPIC = "transition"    # std_msgs/Float64MultiArray, labelled layout (core/transition.py)
EPISODE_TOPIC = "episode_return"   # std_msgs/Float64MultiArray [episode, return, length]
DATASET_TOPIC = "dataset"          # std_msgs/String, JSON announcement of a finished dataset, latched
CHECKPOINT_TOPIC = "checkpoint"    # std_msgs/String, JSON announcement of a new checkpoint, latched

# The two ROS-wide names the nodes use. In a namespaced pipeline they move into its namespace too, so
# that two pipelines in one domain share no topic (each has its own simulator and so its own clock).
GLOBAL_TOPICS = ("/clock", "/diagnostics")
_NAME_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def pipeline_namespace(namespace: str) -> str:
    """"robot1", "/robot1/" or "/fleet/robot1" as ROS writes it ("/robot1"); "" or "/" is the root ("").
    Raises ValueError for a name ROS would refuse."""
    tokens = [t for t in namespace.strip().split("/") if t]
    for token in tokens:
        if not _NAME_TOKEN.fullmatch(token):
            raise ValueError(f"namespace {namespace!r}: {token!r} is not a valid ROS name token "
                             "(letters, digits and underscores, not starting with a digit)")
    return "".join(f"/{t}" for t in tokens)


def node_namespace(node: NodeSpec, namespace: str = "") -> str:
    """The node's full namespace in a pipeline under `namespace` ("" = the root): "/robot1/eval", "/eval", ""."""
    return pipeline_namespace(namespace) + (f"/{node.namespace}" if node.namespace else "")


def remappings(node: NodeSpec, namespace: str = "") -> list[tuple[str, str]]:
    """The node's remaps in a pipeline under `namespace`: its own (root names moved under the namespace),
    and in a namespace the ROS-wide topics as well."""
    ns = pipeline_namespace(namespace)
    remaps = [(src, ns + dst if dst.startswith("/") else dst) for src, dst in node.remaps]
    if ns:
        remaps += [(name, ns + name) for name in GLOBAL_TOPICS]
    return remaps


def namespaced_parameters(data: dict, namespace: str) -> dict:
    """A pipeline parameter file's sections moved under `namespace`, as a node in it looks them up (a node
    section matches the node's fully qualified name: `learner:` is /learner, not /robot1/learner). Wildcard
    sections (`/**`, `/**/x`) stay where they are: they match in every namespace already."""
    tokens = [t for t in pipeline_namespace(namespace).split("/") if t]
    if not tokens:
        return data
    wild = {k: v for k, v in data.items() if str(k).startswith("/**")}
    nested: dict = {k: v for k, v in data.items() if k not in wild}
    for token in reversed(tokens):
        nested = {token: nested}
    return {**nested, **wild}


def ros_arguments(node: NodeSpec, params_file: str, run_dirs: dict[str, str] | None = None,
                  namespace: str = "", use_sim_time: bool = False) -> list[str]:
    """The node's `--ros-args ...` in a pipeline under `namespace`: namespace, remaps, the parameter file
    (already namespaced: `namespaced_parameters`), use_sim_time for every node but the clocks, and with
    `run_dirs` ({"checkpoints": ..., "datasets": ...}) its run-directory parameters."""
    args = ["--ros-args"]
    full = node_namespace(node, namespace)
    if full:
        args += ["-r", f"__ns:={full}"]
    for src, dst in remappings(node, namespace):
        args += ["-r", f"{src}:={dst}"]
    args += ["--params-file", params_file]
    if use_sim_time and not node.publishes_clock:
        args += ["-p", "use_sim_time:=true"]
    if run_dirs is not None:
        for param, template in node.run_dir_params:
            args += ["-p", f"{param}:={template.format(**run_dirs)}"]
    return args
