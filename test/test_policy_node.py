"""The policy node over real rclpy/Fast DDS: one action per observation with the current task's head
(equal to in-process acting), bad observations and unknown tasks refused while serving goes on, hot
reload between observations, a checkpoint that fails to load keeps the old one, path confinement."""

from __future__ import annotations

import json
import os
import shutil

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from helpers import NodeHarness, tiny_run_dir
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray, String

from cugro_ros.core.cugro.policy import CuGROPolicy
from cugro_ros.core.cugro.rollouts import scripted_dataset
from cugro_ros.core.tasks import reference_tasks
from cugro_ros.ros import common
from cugro_ros.ros.nodes.policy import PolicyNode

SEED = 3


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A real 2-task run directory (task_00/, task_01/) trained for a few steps at the `test` profile."""
    return tiny_run_dir(tmp_path_factory.mktemp("policy_run") / "ckpt")


class Probe(Node):
    """Publishes task specs, observations and checkpoint announcements; records actions and diagnostics."""

    def __init__(self, context):
        super().__init__("probe", context=context)
        self.task_pub = self.create_publisher(String, common.TASK_TOPIC, common.LATCHED_QOS)
        self.obs_pub = self.create_publisher(Float64MultiArray, common.OBS_TOPIC, common.OBSERVATION_QOS)
        self.ckpt_pub = self.create_publisher(String, common.CHECKPOINT_TOPIC, common.LATCHED_QOS)
        self.actions: list[np.ndarray] = []
        self.active: list[dict] = []
        self.diagnostics: list[tuple[int, str, dict]] = []
        self.create_subscription(Float64MultiArray, common.ACTION_TOPIC,
                                 lambda m: self.actions.append(np.array(m.data)), common.CONTROL_QOS)
        self.create_subscription(String, "policy/active", lambda m: self.active.append(json.loads(m.data)),
                                 common.ANNOUNCEMENT_QOS)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)

    def _on_diag(self, msg):
        for s in msg.status:
            if s.hardware_id == "policy":
                self.diagnostics.append((s.level[0], s.message, {kv.key: kv.value for kv in s.values}))


class Harness(NodeHarness):
    def __init__(self, context, **params):
        overrides = [Parameter(k, value=v) for k, v in {"seed": SEED, "diagnostics_period_s": 0.2, **params}.items()]
        self.policy = PolicyNode(context=context, parameter_overrides=overrides)
        self.probe = Probe(context)
        super().__init__(context, self.policy, self.probe)

    def set_task(self, spec) -> None:
        self.probe.task_pub.publish(common.task_msg(spec))
        self.spin_until(lambda: self.policy.task == spec, "the task spec to arrive")

    def observe(self, obs) -> None:
        self.probe.obs_pub.publish(common.array_msg(obs))

    def act(self, obs, what: str = "an action") -> np.ndarray:
        before = len(self.probe.actions)
        self.observe(obs)
        self.spin_until(lambda: len(self.probe.actions) > before, what)
        return self.probe.actions[-1]



@pytest.fixture
def harness_factory(rclpy_context):
    made = []

    def make(**params) -> Harness:
        made.append(Harness(rclpy_context, **params))
        return made[-1]

    yield make
    for h in made:
        h.close()


def _observations(n: int, seed: int = 0) -> np.ndarray:
    return scripted_dataset(reference_tasks("halfcheetah_vel", 1, horizon=20)[0], n, seed=seed).obs


def test_one_action_per_observation_with_the_current_tasks_head_equal_to_in_process(run_dir, harness_factory):
    h = harness_factory(checkpoint=str(run_dir))        # a run directory: its newest checkpoint, task_01
    assert h.policy.served.path == (run_dir / "task_01").resolve()
    specs = reference_tasks("halfcheetah_vel", 2, horizon=20)
    obs = _observations(12)
    reference = CuGROPolicy.from_checkpoint(run_dir / "task_01")
    for head in (1, 0):
        h.set_task(specs[head])
        reference.reseed(SEED, head)                  # the node reseeds at every task message
        for o in obs[:6]:
            np.testing.assert_array_equal(h.act(o), reference.act(o, head))
    assert h.policy.counts["actions"] == 12 and sum(h.policy.rejected.values()) == 0
    h.spin_until(lambda: any("decision_p50_ms" in d[2] for d in h.probe.diagnostics), "decision times on diagnostics")
    values = next(d[2] for d in reversed(h.probe.diagnostics) if "decision_p50_ms" in d[2])
    assert float(values["decision_p50_ms"]) > 0 and values["checkpoint"].endswith("task_01")


def test_bad_observations_are_rejected_counted_and_serving_continues(run_dir, harness_factory):
    h = harness_factory(checkpoint=str(run_dir / "task_01"))
    h.set_task(reference_tasks("halfcheetah_vel", 2, horizon=20)[0])
    good = _observations(2)[1]
    nan, inf = good.copy(), good.copy()
    nan[3], inf[0] = np.nan, np.inf
    for k, bad in enumerate((good[:-1], np.concatenate([good, [0.0]]), nan, inf)):
        h.observe(bad)   # one at a time: the observation topic keeps only the latest (depth 1)
        h.spin_until(lambda k=k: sum(h.policy.rejected.values()) == k + 1, f"rejection {k + 1}")
    assert h.probe.actions == []
    assert h.policy.rejected["wrong_length"] == 2 and h.policy.rejected["not_finite"] == 2
    action = h.act(good, "an action after the bad observations")
    assert action.shape == (6,) and np.all(np.abs(action) <= 1.0)
    h.spin_until(lambda: any(d[2].get("rejected_total") == "4" for d in h.probe.diagnostics), "the counts reported")
    assert any(d[0] == 1 for d in h.probe.diagnostics), "a WARN status after rejections"


def test_unknown_task_gets_no_action_and_an_error_on_diagnostics(run_dir, harness_factory):
    h = harness_factory(checkpoint=str(run_dir / "task_00"))   # knows task 0 only
    specs = reference_tasks("halfcheetah_vel", 3, horizon=20)
    moved = type(specs[0])(specs[0].family, 0, {"goal_velocity": 1.9}, 20)   # index 0, other parameters
    obs = _observations(3)
    for unknown in (specs[1], moved):
        h.set_task(unknown)
        h.observe(obs[0])
        h.spin_for(0.3)
        assert h.probe.actions == [], f"acted on {unknown.describe()}"
    assert h.policy.rejected["unknown_task"] == 2
    h.spin_until(lambda: any(d[0] == 2 and "goal_velocity': 1.9" in d[1] for d in h.probe.diagnostics),
                 "an ERROR naming the unknown task")
    h.set_task(specs[0])
    assert h.act(obs[1]).shape == (6,)


def test_hot_reload_between_observations_and_a_failing_checkpoint_keeps_the_old_one(run_dir, harness_factory,
                                                                                      tmp_path):
    root = tmp_path / "ckpt"
    shutil.copytree(run_dir, root)
    h = harness_factory(checkpoint=str(root / "task_00"))
    specs = reference_tasks("halfcheetah_vel", 2, horizon=20)
    h.set_task(specs[1])                                   # not learned by task_00: no action yet ...
    obs = _observations(4)
    h.observe(obs[0])
    h.spin_for(0.2)
    assert h.probe.actions == []
    h.probe.ckpt_pub.publish(common.json_msg({"path": str(root / "task_01")}))
    # ... task_01 is loaded beside it and swapped in; the waiting observation is answered with head 1.
    h.spin_until(lambda: len(h.probe.actions) == 1, "the waiting observation answered after the reload")
    assert h.policy.served.path == (root / "task_01").resolve()
    switches = [str((root / d).resolve()) for d in ("task_00", "task_01")]
    assert [a["checkpoint"] for a in h.policy.history] == switches
    h.spin_until(lambda: [a["checkpoint"] for a in h.probe.active] == switches, "both switches on policy/active")
    # A damaged checkpoint (valid manifest, corrupt weights): reported, task_01 keeps serving.
    bad = root / "task_02"
    shutil.copytree(root / "task_01", bad)
    (bad / "critic.pt").write_bytes(b"not a torch file")
    h.probe.ckpt_pub.publish(common.json_msg({"path": str(bad)}))
    h.spin_until(lambda: h.policy.counts["load_failures"] == 1, "the load failure")
    assert h.policy.served.path == (root / "task_01").resolve() and "critic.pt" in h.policy.last_error
    assert h.act(obs[1]).shape == (6,)
    h.spin_until(lambda: any(d[0] == 2 and "failed to load" in d[1] for d in h.probe.diagnostics),
                 "the failure on diagnostics")


def test_checkpoint_paths_from_messages_are_confined(run_dir, harness_factory, tmp_path):
    root, outside = tmp_path / "ckpt", tmp_path / "elsewhere"
    shutil.copytree(run_dir, root)
    shutil.copytree(run_dir / "task_01", outside / "task_01")
    os.symlink(outside / "task_01", root / "link_out")
    shutil.copytree(run_dir / "task_01", root / "task_02.partial")
    h = harness_factory(checkpoint=str(root / "task_00"))   # roots default to the run directory
    for k, path in enumerate((str(outside / "task_01"), str(root / ".." / "elsewhere" / "task_01"),
                              str(root / "link_out"), str(root / "task_02.partial"), str(root / "missing"),
                              "task_01/../task_00")):
        h.probe.ckpt_pub.publish(common.json_msg({"path": path}))
        h.spin_until(lambda k=k: sum(h.policy.refused.values()) == k + 1, f"refusal of {path}")
    assert dict(h.policy.refused) == {"outside_root": 1, "dotdot": 2, "symlink_escape": 1, "unfinished": 1,
                                      "missing": 1}
    h.spin_for(0.2)
    assert h.policy.served.path == (root / "task_00").resolve() and h.policy.counts["switches"] == 1
    h.probe.ckpt_pub.publish(common.json_msg({"path": "task_01"}))   # relative to the root: accepted
    h.spin_until(lambda: h.policy.served.path == (root / "task_01").resolve(), "the relative path loaded")


def test_parameters_are_validated_when_set(run_dir, harness_factory):
    h = harness_factory(checkpoint=str(run_dir / "task_00"))
    result = h.policy.set_parameters([Parameter("checkpoint", value=str(run_dir / "nope"))])[0]
    assert not result.successful and "nope" in result.reason
    result = h.policy.set_parameters([Parameter("task_index", value=-3)])[0]
    assert not result.successful
    assert h.policy.set_parameters([Parameter("checkpoint", value=str(run_dir / "task_01"))])[0].successful
    h.spin_until(lambda: h.policy.served.path == (run_dir / "task_01").resolve(), "the parameter's checkpoint")
    assert h.policy.set_parameters([Parameter("task_index", value=1)])[0].successful
    assert h.act(_observations(1)[0]).shape == (6,)          # no task topic needed with task_index >= 0
    # iqn candidates need a checkpoint trained with one_pass.enabled: refused, named, and serving goes on
    result = h.policy.set_parameters([Parameter("acting_candidates", value="iqn")])[0]
    assert not result.successful and "one_pass.enabled" in result.reason, result.reason
    result = h.policy.set_parameters([Parameter("acting_candidates", value="fast")])[0]
    assert not result.successful and "acting_candidates" in result.reason
    assert h.policy.set_parameters([Parameter("acting_candidates", value="diffusion")])[0].successful
    assert h.policy.served.policy.acting.candidates == "diffusion"
    assert h.act(_observations(1)[0]).shape == (6,)
    # an override set back to 0 acts with the checkpoint's own setting again, not with the last override
    own = h.policy.served.policy.stored_acting.num_candidates
    assert h.policy.set_parameters([Parameter("num_candidates", value=own + 3)])[0].successful
    assert h.policy.served.policy.acting.num_candidates == own + 3
    h.spin_until(lambda: h.probe.active and h.probe.active[-1]["acting"]["num_candidates"] == own + 3,
                 "~/active to show the acting in service")
    assert h.policy.set_parameters([Parameter("num_candidates", value=0)])[0].successful
    assert h.policy.served.policy.acting.num_candidates == own
    # candidates from the shared mu(a | s) need a checkpoint trained with condition dropout: refused, named
    result = h.policy.set_parameters([Parameter("shared_candidates", value=1)])[0]
    assert not result.successful and "shared_candidates" in result.reason, result.reason
    assert h.policy.get_parameter("shared_candidates").value == -1
    assert h.policy.served.policy.acting.shared_candidates == 0
    assert h.act(_observations(1)[0]).shape == (6,)


def test_a_checkpoint_parameter_set_is_loaded_before_it_is_accepted_and_shows_what_serves(run_dir, harness_factory,
                                                                                         tmp_path):
    root = tmp_path / "ckpt"
    shutil.copytree(run_dir, root)
    bad = root / "task_05"
    shutil.copytree(root / "task_01", bad)
    (bad / "behavior.pt").write_bytes(b"not a torch file")
    h = harness_factory(checkpoint=str(root / "task_00"), follow_announcements=False)
    result = h.policy.set_parameters([Parameter("checkpoint", value=str(bad))])[0]
    assert not result.successful and str(bad) in result.reason and "behavior.pt" in result.reason
    assert h.policy.get_parameter("checkpoint").value == str(root / "task_00")
    # An announcement while announcements are not followed waits; following them loads the newest one,
    # and `checkpoint` then names it (what is in service, whoever chose it).
    h.probe.ckpt_pub.publish(common.json_msg({"path": str(root / "task_01")}))
    h.spin_until(lambda: h.policy._last_announcement is not None, "the announcement to arrive")
    assert h.policy.served.path == (root / "task_00").resolve()
    assert h.policy.set_parameters([Parameter("follow_announcements", value=True)])[0].successful
    h.spin_until(lambda: h.policy.served.path == (root / "task_01").resolve(), "the kept announcement loaded")
    assert h.policy.get_parameter("checkpoint").value == str((root / "task_01").resolve())
    result = h.policy.set_parameters([Parameter("task_index", value=2)])[0]
    assert not result.successful and "not learned" in result.reason
