"""The dataset file API in one place: write, read, inspect and recover MCAP dataset files.

    write_dataset(path, dataset) -> Path      # arrays -> one finished file, as the recorder writes it
    read_dataset(paths) -> Dataset            # one or more files of one task, validated
    dataset_info(path) -> dict                # summary and metadata, no decoding
    recover_file(path, out=None) -> Path      # a finished copy of a file whose writer was killed

The format is described in dataset_format.py and docs/datasets.md.
"""

from cugro_ros.core.data.dataset import Dataset, DatasetError
from cugro_ros.core.data.dataset_format import DatasetWriter, dataset_file_name, write_dataset
from cugro_ros.core.data.dataset_reader import dataset_info, read_dataset
from cugro_ros.core.data.recover import RecoveryReport, recover_file

__all__ = ["Dataset", "DatasetError", "DatasetWriter", "RecoveryReport", "dataset_file_name", "dataset_info",
           "read_dataset", "recover_file", "write_dataset"]
