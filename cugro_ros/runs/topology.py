"""The pipeline's nodes, once: `cugro pipeline` (ros/coordinator.py), the pipeline profiles
(runs/pipeline_profile.py) and launch/continual.launch.py all read this table.

Adding a node: its file under ros/nodes/, its entry point in setup.py, a row here, its docs.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class NodeSpec:
    key: str                                  # unique: log file name, the coordinator's handle
    executable: str                           # install/cugro_ros/lib/cugro_ros/<executable>
    name: str                                 # the node's name
    namespace: str = ""                       # "" or e.g. "eval": /eval/<name>
    remaps: tuple[tuple[str, str], ...] = ()  # (from, to), as `-r from:=to`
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
    NodeSpec("eval_simulator", "simulator", "simulator", namespace="eval"),
    NodeSpec("recorder", "recorder", "recorder", run_dir_params=(("output_dir", "{datasets}"),), stop_group=1),
    NodeSpec("simulator", "simulator", "simulator", stop_group=0),
    NodeSpec("collector", "collector", "collector", stop_group=0, starts_last=True),
)
NODE_SECTIONS = {node.key: node.section for node in NODES}


def stop_groups() -> list[list[NodeSpec]]:
    """The nodes in the order `cugro pipeline` stops them, grouped (a group is interrupted together)."""
    return [[n for n in NODES if n.stop_group == g] for g in sorted({n.stop_group for n in NODES})]


def ros_arguments(node: NodeSpec, params_file: str, run_dirs: dict[str, str] | None = None) -> list[str]:
    """The node's `--ros-args ...`: namespace, remaps, the parameter file, and with `run_dirs`
    ({"checkpoints": ..., "datasets": ...}) its run-directory parameters."""
    args = ["--ros-args"]
    if node.namespace:
        args += ["-r", f"__ns:=/{node.namespace}"]
    for src, dst in node.remaps:
        args += ["-r", f"{src}:={dst}"]
    args += ["--params-file", params_file]
    if run_dirs is not None:
        for param, template in node.run_dir_params:
            args += ["-p", f"{param}:={template.format(**run_dirs)}"]
    return args
