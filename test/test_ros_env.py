import os
import subprocess
import sys

from cugro_ros.ros.env import claim_domain_id


def test_session_fixture_isolates_dds(ros_domain_id):
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert 1 <= ros_domain_id <= 100
    assert "ROS_LOCALHOST_ONLY" not in os.environ


def test_two_sessions_get_different_domains(ros_domain_id):
    # Another process claiming a domain while this session holds its own never gets ours.
    code = "from cugro_ros.ros.env import claim_domain_id; print(claim_domain_id())"
    seen = {int(subprocess.check_output([sys.executable, "-c", code], text=True)) for _ in range(3)}
    assert ros_domain_id not in seen


def test_claims_within_a_process_are_distinct():
    assert len({claim_domain_id() for _ in range(5)}) == 5
