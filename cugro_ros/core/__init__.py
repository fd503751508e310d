"""The ROS-free core: importable and tested without rclpy."""
