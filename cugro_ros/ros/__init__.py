"""Everything that talks ROS 2: node helpers (`common`), DDS isolation (`env`), the pipeline
coordinator and the nodes. The only layer that imports rclpy (docs/architecture.md).

Importing this package imports no rclpy: `env.isolate_ros_env()` must run before rclpy loads.
"""
