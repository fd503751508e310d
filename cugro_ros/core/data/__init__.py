"""Offline datasets: transition arrays plus the task they came from."""

from cugro_ros.core.data.dataset import Dataset, DatasetError

__all__ = ["Dataset", "DatasetError"]
