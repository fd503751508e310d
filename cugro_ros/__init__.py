"""cugro_ros: continual offline RL (CuGRO) as a ROS 2 node suite.

`cugro_ros.core` is ROS-free (tasks, datasets, agents, diffusion, CuGRO); `cugro_ros.ros.nodes`
holds the thin rclpy nodes that translate between topics and the core.
"""

from cugro_ros.core.version import __version__

__all__ = ["__version__"]
