"""The mapping file (core/bridge/mapping.py), reading and writing message fields (fields.py) and the live
observation's freshness (assembler.py), with real messages: rclpy's message classes and messages that
rosbags deserialised from CDR bytes."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64MultiArray

from cugro_ros.core.bridge.assembler import ObservationAssembler, StaleObservation
from cugro_ros.core.bridge.fields import FieldError, extract, fill_action, header_stamp_s
from cugro_ros.core.bridge.mapping import MappingError, load_mapping, parse_mapping

TS = get_typestore(Stores.ROS2_JAZZY)

MAPPING = {
    "observation": [
        {"topic": "/joint_states", "type": "sensor_msgs/msg/JointState", "joints": ["shoulder", "elbow"],
         "fields": ["position", "velocity"]},
        {"topic": "/odom", "type": "nav_msgs/msg/Odometry",
         "fields": ["twist.twist.linear.x", "twist.twist.angular.z"]},
        {"topic": "/imu", "type": "sensor_msgs/msg/Imu", "fields": ["angular_velocity.z"]},
        {"topic": "/cmd_vel_in", "type": "geometry_msgs/msg/Twist", "fields": ["linear.x"]},
        {"topic": "/extra", "type": "std_msgs/msg/Float64MultiArray", "size": 3},
        {"topic": "/picked", "type": "std_msgs/msg/Float64MultiArray", "indices": [0, 2]},
    ],
    "max_age_s": 0.2,
    "time": "receipt",
    "action": {"topic": "/forward_position_controller/commands", "type": "std_msgs/msg/Float64MultiArray", "size": 2},
    "reward": {"topic": "/reward", "type": "std_msgs/msg/Float64"},
    "episode_end": {"topic": "/episode_end", "type": "std_msgs/msg/Bool"},
    "alignment": {"tolerance_s": 0.05},
}


def _with(**changes):
    data = yaml.safe_load(yaml.safe_dump(MAPPING))   # a deep copy
    for path, value in changes.items():
        target, *keys = path.split("__")
        node = data
        parts = [target, *keys]
        for part in parts[:-1]:
            node = node[int(part)] if isinstance(node, list) else node[part]
        last = parts[-1]
        if value is _DELETE:
            del node[last]
        elif isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value
    return data


_DELETE = object()


def _error(data, source="robot.yaml") -> str:
    with pytest.raises(MappingError) as info:
        parse_mapping(data, source)
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"{source}: "), message
    return message


# ---- the mapping file ------------------------------------------------------------------------------------


def test_the_full_form_loads_with_sizes_and_topics(tmp_path):
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(MAPPING))
    m = load_mapping(path)
    assert m.source == str(path)
    assert [s.size for s in m.observation] == [4, 2, 1, 1, 3, 2] and m.observation_size == 13
    assert m.observation[0].joints == ("shoulder", "elbow") and m.observation[0].fields == ("position", "velocity")
    assert m.observation[5].indices == (0, 2)
    assert m.action_size == 2 and m.action.fields == ("data",)
    assert (m.max_age_s, m.time, m.tolerance_s, m.max_gap_s) == (0.2, "receipt", 0.05, 1.0)
    assert m.reward.topic == "/reward" and m.reward.field == "data" and m.episode_end.type == "std_msgs/msg/Bool"
    assert m.topics() == [(s["topic"], s["type"]) for s in MAPPING["observation"]] + [
        ("/forward_position_controller/commands", "std_msgs/msg/Float64MultiArray"),
        ("/reward", "std_msgs/msg/Float64"), ("/episode_end", "std_msgs/msg/Bool")]


def test_the_other_action_and_reward_forms():
    twist = parse_mapping(_with(action={"topic": "/cmd_vel", "type": "geometry_msgs/msg/Twist",
                                        "fields": ["linear.x", "angular.z"]}), "m.yaml")
    assert twist.action.size == 2 and twist.action.fields == ("linear.x", "angular.z")
    joints = parse_mapping(_with(action={"topic": "/joint_commands", "type": "sensor_msgs/msg/JointState",
                                         "joints": ["a", "b", "c"], "field": "velocity"}), "m.yaml")
    assert joints.action.size == 3 and joints.action.fields == ("velocity",)
    fn = parse_mapping(_with(reward={"function": "my_pkg.rewards:fn"}), "m.yaml")
    assert fn.reward.function == "my_pkg.rewards:fn" and fn.reward.topic == ""
    bare = parse_mapping(_with(reward=_DELETE, episode_end=_DELETE, alignment=_DELETE, max_age_s=_DELETE), "m.yaml")
    assert bare.reward is None and bare.episode_end is None and bare.max_age_s == 0.5 and bare.tolerance_s == 0.5


@pytest.mark.parametrize("changes, key, words", [
    ({"observation__1__fields__0": "twist.twist.linear.w"}, "observation[1].fields[0]",
     "geometry_msgs/msg/Vector3 has no field 'w'"),
    ({"observation__1__fields__0": "twist.twist"}, "observation[1].fields[0]", "not a float"),
    ({"observation__1__fields__0": "header.stamp.sec"}, "observation[1].fields[0]", "int32"),
    ({"observation__1__fields__0": "pose.covariance"}, "observation[1].fields[0]", "an array"),
    ({"observation__2__fields__0": "angular_velocity.zz"}, "observation[2].fields[0]", "did you mean 'z'"),
    ({"observation__1__type": "nav_msgs/msg/Odometri"}, "observation[1].type",
     "(no ROS 2 Jazzy message type of that name)"),
    ({"observation__1__type": "nav_msgs/msg/Odometri"}, "observation[1].type", "did you mean 'nav_msgs/msg/Odometry'"),
    ({"observation__1__type": "sensor_msgs/msg/LaserScan"}, "observation[1].type", "not supported"),
    ({"observation__0__type": "sensor_msgs/JointState"}, "observation[0].type",
     "did you mean 'sensor_msgs/msg/JointState'"),
    ({"observation__0__fields": ["position", "accel"]}, "observation[0].fields[1]", "not a JointState field"),
    ({"observation__0__joints": []}, "observation[0].joints", "non-empty list"),
    ({"observation__0__joints": ["a", "a"]}, "observation[0].joints", "twice"),
    ({"observation__0__size": 4}, "observation[0].size", "not used here"),
    ({"observation__4__size": _DELETE}, "observation[4]", "exactly one of size"),
    ({"observation__4__size": 0}, "observation[4].size", "whole number"),
    ({"observation__0__topic": "joint states"}, "observation[0].topic", "ROS topic name"),
    ({"observation__0__jionts": ["a"]}, "observation[0].jionts", "did you mean 'joints'"),
    ({"max_ages": 1}, "max_ages", "did you mean 'max_age_s'"),
    ({"max_age_s": -1}, "max_age_s", "> 0"),
    ({"time": "headers"}, "time", "did you mean 'header'"),
    ({"alignment__tolerance": 0.1}, "alignment.tolerance", "did you mean 'tolerance_s'"),
    ({"action": _DELETE}, "action", "required"),
    ({"observation": []}, "observation", "non-empty list"),
    ({"action__type": "sensor_msgs/msg/Imu"}, "action.type", "not supported for an action"),
    ({"action__size": _DELETE}, "action.size", "required"),
    ({"action": {"topic": "/j", "type": "sensor_msgs/msg/JointState", "joints": ["a"], "field": "positon"}},
     "action.field", "did you mean 'position'"),
    ({"action": {"topic": "/c", "type": "geometry_msgs/msg/Twist", "fields": ["linear.q"]}}, "action.fields[0]",
     "has no field 'q'"),
    ({"action__topic": "/odom"}, "action.topic", "mapped as std_msgs/msg/Float64MultiArray here"),
    ({"action__topic": "/extra"}, "action.topic", "only observation sources may share a topic"),
    ({"reward__type": "std_msgs/msg/Int32"}, "reward.type", "not supported for a reward"),
    ({"reward__field": "value"}, "reward.field", "has no field 'value'"),
    ({"reward": {"function": "os.path:join"}}, "reward", "standard library"),
    ({"reward": {"function": "my_pkg._private:fn"}}, "reward", "private"),
    ({"reward": {"function": "not a reference"}}, "reward.function", "'module:function'"),
    ({"reward": {"function": "m:f", "topic": "/r"}}, "reward", "exactly one of topic"),
    ({"episode_end__type": "std_msgs/msg/Float64"}, "episode_end.type", "not supported for an episode end"),
])
def test_each_error_names_the_file_and_the_key(changes, key, words):
    message = _error(_with(**changes))
    assert message.startswith(f"robot.yaml: {key}: ") or f": {key} " in message, message
    assert words in message, message


def test_a_file_that_cannot_be_read_or_parsed_is_named(tmp_path):
    with pytest.raises(MappingError, match=r"cannot read mapping file '.*nothing.yaml'"):
        load_mapping(tmp_path / "nothing.yaml")
    (tmp_path / "broken.yaml").write_text("observation: [\n")
    with pytest.raises(MappingError, match=r"mapping file '.*broken.yaml' is not valid YAML") as info:
        load_mapping(tmp_path / "broken.yaml")
    assert "\n" not in str(info.value)
    (tmp_path / "list.yaml").write_text("- a\n")
    with pytest.raises(MappingError, match=r"list.yaml: the mapping: must be a mapping"):
        load_mapping(tmp_path / "list.yaml")


# ---- reading fields ---------------------------------------------------------------------------------------


def _rclpy_joint_state(names, position, velocity, effort=()):
    msg = JointState()
    msg.name = list(names)
    msg.position, msg.velocity, msg.effort = list(position), list(velocity), list(effort)
    return msg


def _rosbags(type_name: str, **fields):
    """A message deserialised by rosbags from the CDR bytes rosbags serialised (what a bag reader returns)."""
    msg = _rosbags_instance(type_name, **fields)
    return TS.deserialize_cdr(TS.serialize_cdr(msg, type_name), type_name)


def _rosbags_instance(type_name: str, **fields):
    T = TS.types
    stamp = T["builtin_interfaces/msg/Time"](sec=fields.pop("sec", 0), nanosec=fields.pop("nanosec", 0))
    header = T["std_msgs/msg/Header"](stamp=stamp, frame_id="")
    if type_name == "sensor_msgs/msg/JointState":
        return T[type_name](header=header, name=fields["name"],
                            **{k: np.asarray(fields.get(k, []), dtype=np.float64)
                               for k in ("position", "velocity", "effort")})
    if type_name == "std_msgs/msg/Float64MultiArray":
        layout = T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
        return T[type_name](layout=layout, data=np.asarray(fields.get("data", []), dtype=np.float64))
    raise AssertionError(type_name)


def _mapping():
    return parse_mapping(MAPPING, "robot.yaml")


@pytest.mark.parametrize("kind", ["rclpy", "rosbags"])
def test_joints_are_read_by_name_whatever_the_message_order(kind):
    names, position, velocity = ["wrist", "elbow", "shoulder"], [0.1, -0.25, 1.5e-3], [3.0, 2.0, 1.0]
    msg = _rclpy_joint_state(names, position, velocity) if kind == "rclpy" else \
        _rosbags("sensor_msgs/msg/JointState", name=names, position=position, velocity=velocity)
    values = extract(_mapping().observation[0], msg)
    assert values.dtype == np.float64
    assert values.tolist() == [1.5e-3, -0.25, 1.0, 2.0]   # shoulder, elbow positions, then their velocities


@pytest.mark.parametrize("kind", ["rclpy", "rosbags"])
def test_a_missing_joint_a_short_field_and_nan_are_refused(kind):
    source = _mapping().observation[0]

    def js(names, position, velocity):
        return _rclpy_joint_state(names, position, velocity) if kind == "rclpy" else \
            _rosbags("sensor_msgs/msg/JointState", name=names, position=position, velocity=velocity)

    with pytest.raises(FieldError, match=r"joint 'elbow' missing from /joint_states \(the JointState names: "
                                         r"shoulder, wrist\)"):
        extract(source, js(["shoulder", "wrist"], [1.0, 2.0], [1.0, 2.0]))
    with pytest.raises(FieldError, match=r"/joint_states: JointState velocity has 0 entries for 2 joint names"):
        extract(source, js(["elbow", "shoulder"], [1.0, 2.0], []))
    with pytest.raises(FieldError, match=r"/joint_states: position of joint 'elbow' is nan, not a finite number"):
        extract(source, js(["elbow", "shoulder"], [math.nan, 2.0], [1.0, 2.0]))
    with pytest.raises(FieldError, match=r"velocity of joint 'shoulder' is inf"):
        extract(source, js(["elbow", "shoulder"], [1.0, 2.0], [1.0, math.inf]))
    with pytest.raises(FieldError, match=r"beyond float32's range"):
        extract(source, js(["elbow", "shoulder"], [1e300, 2.0], [1.0, 2.0]))
    with pytest.raises(FieldError, match=r"names joint 'elbow' twice"):
        extract(source, js(["elbow", "elbow", "shoulder"], [1.0, 2.0, 3.0], [1.0, 2.0, 3.0]))
    # an unmapped joint may hold anything
    assert extract(source, js(["x", "elbow", "shoulder"], [math.nan, 2.0, 3.0], [0.0, 5.0, 6.0])).tolist() == \
        [3.0, 2.0, 6.0, 5.0]


def test_dotted_paths_of_rclpy_and_rosbags_messages():
    m = _mapping()
    odom = Odometry()
    odom.twist.twist.linear.x, odom.twist.twist.angular.z = 0.75, -0.125
    imu = Imu()
    imu.angular_velocity.z = 2.5
    twist = Twist()
    twist.linear.x = -1.0
    assert extract(m.observation[1], odom).tolist() == [0.75, -0.125]
    assert extract(m.observation[2], imu).tolist() == [2.5]
    assert extract(m.observation[3], twist).tolist() == [-1.0]
    raw = TS.serialize_cdr(_rosbags_odometry(0.75, -0.125), "nav_msgs/msg/Odometry")
    assert extract(m.observation[1], TS.deserialize_cdr(raw, "nav_msgs/msg/Odometry")).tolist() == [0.75, -0.125]
    odom.twist.twist.angular.z = math.nan
    with pytest.raises(FieldError, match=r"/odom: twist.twist.angular.z is nan"):
        extract(m.observation[1], odom)


def _rosbags_odometry(vx: float, wz: float):
    T = TS.types
    v3 = T["geometry_msgs/msg/Vector3"]
    header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=5), frame_id="odom")
    pose = T["geometry_msgs/msg/PoseWithCovariance"](
        pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                                         orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)),
        covariance=np.zeros(36))
    twist = T["geometry_msgs/msg/TwistWithCovariance"](
        twist=T["geometry_msgs/msg/Twist"](linear=v3(x=vx, y=0.0, z=0.0), angular=v3(x=0.0, y=0.0, z=wz)),
        covariance=np.zeros(36))
    return T["nav_msgs/msg/Odometry"](header=header, child_frame_id="base", pose=pose, twist=twist)


@pytest.mark.parametrize("kind", ["rclpy", "rosbags"])
def test_float64_multi_array_size_and_indices(kind):
    m = _mapping()

    def arr(values):
        if kind == "rosbags":
            return _rosbags("std_msgs/msg/Float64MultiArray", data=values)
        msg = Float64MultiArray()
        msg.data = list(values)
        return msg

    assert extract(m.observation[4], arr([1.0, 2.0, 3.0])).tolist() == [1.0, 2.0, 3.0]
    assert extract(m.observation[5], arr([1.0, 2.0, 3.0, 4.0])).tolist() == [1.0, 3.0]
    with pytest.raises(FieldError, match=r"/extra: data has 2 entries; the mapping says size 3"):
        extract(m.observation[4], arr([1.0, 2.0]))
    with pytest.raises(FieldError, match=r"/picked: data has 2 entries; the mapping takes entry 2"):
        extract(m.observation[5], arr([1.0, 2.0]))
    with pytest.raises(FieldError, match=r"/picked: data\[2\] is nan"):
        extract(m.observation[5], arr([1.0, 2.0, math.nan]))


def test_header_stamp():
    js = JointState()
    js.header.stamp.sec, js.header.stamp.nanosec = 12, 500_000_000
    assert header_stamp_s(js) == 12.5
    assert header_stamp_s(_rosbags("sensor_msgs/msg/JointState", name=[], sec=3, nanosec=250_000_000)) == 3.25
    assert header_stamp_s(Twist()) is None


# ---- writing an action ------------------------------------------------------------------------------------


def test_fill_action_into_rclpy_and_rosbags_messages():
    m = _mapping()
    msg = Float64MultiArray()
    fill_action(m.action, msg, np.array([0.5, -0.25]))
    assert msg.data.tolist() == [0.5, -0.25]
    bag_msg = _rosbags_instance("std_msgs/msg/Float64MultiArray")
    fill_action(m.action, bag_msg, np.array([0.5, -0.25]))
    back = TS.deserialize_cdr(TS.serialize_cdr(bag_msg, "std_msgs/msg/Float64MultiArray"),
                              "std_msgs/msg/Float64MultiArray")
    assert back.data.tolist() == [0.5, -0.25]
    with pytest.raises(FieldError, match=r"action of shape \(3,\); the mapping's action has 2 entries"):
        fill_action(m.action, Float64MultiArray(), np.zeros(3))
    with pytest.raises(FieldError, match=r"/forward_position_controller/commands: data\[1\] is nan"):
        fill_action(m.action, Float64MultiArray(), np.array([0.0, math.nan]))

    twist_map = parse_mapping(_with(action={"topic": "/cmd_vel", "type": "geometry_msgs/msg/Twist",
                                            "fields": ["linear.x", "angular.z"]}), "m.yaml")
    twist = Twist()
    fill_action(twist_map.action, twist, np.array([0.3, -0.7]))
    assert (twist.linear.x, twist.angular.z, twist.linear.y) == (0.3, -0.7, 0.0)

    joint_map = parse_mapping(_with(action={"topic": "/joint_commands", "type": "sensor_msgs/msg/JointState",
                                            "joints": ["a", "b"], "field": "velocity"}), "m.yaml")
    js = JointState()
    fill_action(joint_map.action, js, np.array([1.0, 2.0]))
    assert list(js.name) == ["a", "b"] and js.velocity.tolist() == [1.0, 2.0] and len(js.position) == 0
    bag_js = _rosbags_instance("sensor_msgs/msg/JointState", name=[])
    fill_action(joint_map.action, bag_js, np.array([1.0, 2.0]))
    back = TS.deserialize_cdr(TS.serialize_cdr(bag_js, "sensor_msgs/msg/JointState"), "sensor_msgs/msg/JointState")
    assert back.name == ["a", "b"] and back.velocity.tolist() == [1.0, 2.0]


# ---- freshness --------------------------------------------------------------------------------------------


def _small_mapping(**extra):
    return parse_mapping({
        "observation": [MAPPING["observation"][0], MAPPING["observation"][2]], "max_age_s": 0.2,
        "action": MAPPING["action"], **extra}, "small.yaml")


def _imu(z: float, sec: int = 0, nanosec: int = 0) -> Imu:
    msg = Imu()
    msg.angular_velocity.z = z
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    return msg


def test_missing_and_stale_sources_raise_with_the_reason_and_are_counted():
    a = ObservationAssembler(_small_mapping())
    js = _rclpy_joint_state(["elbow", "shoulder"], [1.0, 2.0], [3.0, 4.0])
    with pytest.raises(StaleObservation) as info:
        a.observation(10.0)
    assert info.value.reason == "missing" and info.value.topics == ("/joint_states", "/imu")
    a.update("/joint_states", js, 10.0)
    with pytest.raises(StaleObservation) as info:
        a.observation(10.0)
    assert info.value.reason == "missing" and info.value.topics == ("/imu",)
    a.update("/imu", _imu(0.5), 10.1)
    assert a.observation(10.15).tolist() == [2.0, 1.0, 4.0, 3.0, 0.5]
    with pytest.raises(StaleObservation, match=r"/joint_states: newest message 0.25 s old, older than 0.2 s") as info:
        a.observation(10.25)
    assert info.value.reason == "stale" and info.value.topics == ("/joint_states",)
    # a bad message raises and leaves the previous good one in place
    with pytest.raises(FieldError, match="joint 'elbow' missing"):
        a.update("/joint_states", _rclpy_joint_state(["shoulder"], [9.0], [9.0]), 10.2)
    with pytest.raises(StaleObservation):
        a.observation(10.25)
    a.update("/joint_states", js, 10.2)
    assert a.observation(10.25).tolist() == [2.0, 1.0, 4.0, 3.0, 0.5]
    assert a.counts == {"accepted": 3, "bad": 1, "observations": 2, "missing": 2, "stale": 2}
    with pytest.raises(KeyError, match="/odom is not an observation topic of small.yaml"):
        a.update("/odom", Odometry(), 10.0)


def test_time_header_uses_the_stamp_of_types_that_have_one():
    a = ObservationAssembler(_small_mapping(time="header"))
    js = _rclpy_joint_state(["elbow", "shoulder"], [1.0, 2.0], [3.0, 4.0])
    js.header.stamp.sec = 100
    a.update("/joint_states", js, 500.0)           # received much later: the stamp counts
    a.update("/imu", _imu(0.5, 100, 100_000_000), 500.0)
    assert a.observation(100.15).tolist() == [2.0, 1.0, 4.0, 3.0, 0.5]
    with pytest.raises(StaleObservation) as info:
        a.observation(100.25)
    assert info.value.reason == "stale" and info.value.topics == ("/joint_states",)
    with pytest.raises(FieldError, match=r"/imu: header.stamp is zero"):
        a.update("/imu", _imu(0.5), 500.0)
