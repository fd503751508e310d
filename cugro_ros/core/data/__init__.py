"""Offline datasets: transition arrays plus the task they came from."""

from cugro_ros.core.data.dataset import Dataset, DatasetError
from cugro_ros.core.data.mcap_io import dataset_info, read_dataset, write_dataset

__all__ = ["Dataset", "DatasetError", "dataset_info", "read_dataset", "write_dataset"]
