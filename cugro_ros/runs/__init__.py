"""The ROS-free experiment layer: run directories, the trainer, benchmarks, collection, the pipeline
profile and the learn-job protocol. Imports `cugro_ros.core` only (docs/architecture.md)."""
