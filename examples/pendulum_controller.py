"""The lab's own controller for the stand-in robot (examples/stand_in_robot.py): a noisy energy swing-up
with a PD hold near the top. It answers each joint state with one torque command; its noise makes the
recorded behaviour varied enough to learn from. Plain rclpy, default QoS, nothing of cugro_ros.

    python examples/pendulum_controller.py --noise 0.5 --seed 0
"""

from __future__ import annotations

import argparse
import math
import signal
import sys

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray


def swing_up(theta: float, theta_dot: float) -> float:
    """Torque in [-2, 2] for Pendulum-v1 (g 10, m 1, l 1; theta 0 upright)."""
    if math.cos(theta) > 0.9:                                     # near the top: hold it
        return float(np.clip(-8.0 * theta - 1.5 * theta_dot, -2.0, 2.0))
    energy = 0.5 * theta_dot ** 2 + 10.0 * (math.cos(theta) - 1.0)   # 0 at rest upright
    return float(np.clip(-2.0 * np.sign(theta_dot * energy or 1.0), -2.0, 2.0))


class PendulumController(Node):
    def __init__(self, noise: float, seed: int):
        super().__init__("pendulum_controller")
        self.noise, self.rng = noise, np.random.default_rng(seed)
        self.pub = self.create_publisher(Float64MultiArray, "/pendulum_controller/commands", 10)
        self.create_subscription(JointState, "/joint_states", self.on_state, 10)

    def on_state(self, msg: JointState) -> None:
        i = list(msg.name).index("pendulum_joint")
        torque = swing_up(msg.position[i], msg.velocity[i]) + self.noise * float(self.rng.normal())
        self.pub.publish(Float64MultiArray(data=[float(np.clip(torque, -2.0, 2.0))]))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--noise", type=float, default=0.5, help="standard deviation of the torque noise")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    rclpy.init()
    node = PendulumController(args.noise, args.seed)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:        # a timer publishing while Ctrl-C shuts the context down
        if rclpy.ok():
            raise
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)     # a second Ctrl-C must not break the clean stop
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
