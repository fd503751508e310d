"""Keep DDS on loopback and give each run a ROS domain of its own.

Every entry point that may start rclpy (tests, scripts, benchmarks, the pipeline) calls
`isolate_ros_env()` before importing rclpy. Without it Fast DDS multicasts discovery off the
machine, and two runs on one host on the same domain see each other's topics.
"""

from __future__ import annotations

import fcntl
import os
import random
import tempfile

# Domain ids 0..101 map to unicast ports below the ephemeral range for any participant count.
_DOMAIN_RANGE = range(1, 101)
_held_locks: list[int] = []


def claim_domain_id(rng: random.Random | None = None) -> int:
    """Return a ROS_DOMAIN_ID that no other live process on this host has claimed.

    The claim is an flock on a file in the temp dir, held until this process exits, so two
    concurrent test sessions never share a domain.
    """
    rng = rng or random.Random(os.getpid() ^ int.from_bytes(os.urandom(4), "little"))
    candidates = list(_DOMAIN_RANGE)
    rng.shuffle(candidates)
    for domain in candidates:
        path = os.path.join(tempfile.gettempdir(), f"cugro_ros_domain_{domain}.lock")
        fd = os.open(path, os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        _held_locks.append(fd)
        return domain
    raise RuntimeError(f"no free ROS_DOMAIN_ID in {_DOMAIN_RANGE}: too many cugro_ros runs on this host")


def isolate_ros_env(environ: dict | None = None, *, keep_domain: bool = True) -> dict:
    """Set ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a claimed ROS_DOMAIN_ID in `environ`.

    `keep_domain=True` respects a ROS_DOMAIN_ID the user already exported (a user who runs
    several nodes by hand wants them to meet); tests pass False to always get a fresh one.
    Returns the environment it modified (os.environ by default).
    """
    env = os.environ if environ is None else environ
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)  # deprecated in Jazzy; conflicts warn
    if not (keep_domain and env.get("ROS_DOMAIN_ID")):
        env["ROS_DOMAIN_ID"] = str(claim_domain_id())
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    return env
