"""A stand-in robot: gymnasium's Pendulum-v1 behind the standard topics a ros2_control robot has.

    /joint_states                   sensor_msgs/JointState      pendulum_joint: position (rad, in [-pi, pi)),
                                                                velocity (rad/s), effort (the torque applied)
    /pendulum_controller/commands   std_msgs/Float64MultiArray  [torque]: a forward_command_controller's input
    /reward                         std_msgs/Float64            the reward of the step just taken
    /episode_end                    std_msgs/Bool               true after the last step of an episode

Every 1/rate s it applies the newest command and steps the pendulum, publishing the step's reward, the
new joint state and, when the episode is over, an episode end and at once the reset state.
Without a command newer than --command-timeout it holds still and publishes its state again. Plain
rclpy with default QoS and nothing of cugro_ros: it stands for the lab's robot driver, which the suite
must work with as it is.

    python examples/stand_in_robot.py --rate 50 --horizon 100 --seed 0
"""

from __future__ import annotations

import argparse
import math
import signal
import sys

import gymnasium as gym
import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64, Float64MultiArray


class StandInRobot(Node):
    def __init__(self, rate: float, horizon: int, seed: int, command_timeout: float):
        super().__init__("stand_in_robot")
        self.env = gym.make("Pendulum-v1", max_episode_steps=horizon)
        self.seed, self.episode = seed, 0
        self.command_timeout = command_timeout
        self.command: float | None = None
        self.command_time = None
        self.counts = {"steps": 0, "commands": 0, "bad_commands": 0, "no_command_steps": 0, "episodes": 0}
        self.joint_pub = self.create_publisher(JointState, "/joint_states", 10)
        self.reward_pub = self.create_publisher(Float64, "/reward", 10)
        self.end_pub = self.create_publisher(Bool, "/episode_end", 10)
        self.create_subscription(Float64MultiArray, "/pendulum_controller/commands", self.on_command, 10)
        self.torque = 0.0
        self.reset_pending = True
        self.create_timer(1.0 / rate, self.tick)

    def on_command(self, msg: Float64MultiArray) -> None:
        values = list(msg.data)
        if len(values) != 1 or not math.isfinite(values[0]):
            self.counts["bad_commands"] += 1          # a real driver refuses it and keeps the last good one
            return
        self.command, self.command_time = float(values[0]), self.get_clock().now()
        self.counts["commands"] += 1

    def publish_state(self) -> None:
        theta, theta_dot = self.env.unwrapped.state
        msg = JointState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.name = ["pendulum_joint"]
        msg.position = [float((theta + math.pi) % (2 * math.pi) - math.pi)]
        msg.velocity = [float(theta_dot)]
        msg.effort = [self.torque]
        self.joint_pub.publish(msg)

    def tick(self) -> None:
        if self.reset_pending:
            self.env.reset(seed=self.seed + self.episode)
            self.reset_pending, self.command, self.torque = False, None, 0.0
            self.publish_state()
            return
        fresh = (self.command is not None and
                 (self.get_clock().now() - self.command_time).nanoseconds * 1e-9 <= self.command_timeout)
        if not fresh:
            self.counts["no_command_steps"] += 1     # no command: the robot holds (a stand-in for a safe stop)
            self.publish_state()                      # and keeps publishing its state, as a driver does
            return
        self.torque = float(np.clip(self.command, -2.0, 2.0))
        self.command = None                           # one command per step
        _, reward, terminated, truncated, _ = self.env.step(np.array([self.torque], dtype=np.float32))
        self.counts["steps"] += 1
        self.reward_pub.publish(Float64(data=float(reward)))
        self.publish_state()
        if terminated or truncated:
            self.end_pub.publish(Bool(data=True))
            self.episode += 1
            self.counts["episodes"] += 1
            self.reset_pending = True
            self.tick()                               # the reset state at once, as a driver publishes it


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=50.0, help="steps per second (wall clock)")
    parser.add_argument("--horizon", type=int, default=100, help="steps per episode")
    parser.add_argument("--seed", type=int, default=0, help="episode e starts from seed + e")
    parser.add_argument("--command-timeout", type=float, default=0.5, help="seconds a command stays valid")
    args = parser.parse_args(argv)
    rclpy.init()
    node = StandInRobot(args.rate, args.horizon, args.seed, args.command_timeout)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:        # a timer publishing while Ctrl-C shuts the context down
        if rclpy.ok():
            raise
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)     # a second Ctrl-C must not break the clean stop
        print(f"stand_in_robot: {node.counts}", flush=True)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
