"""Demonstrations to and from dataset directories (issue #32, item 4): `imitation`'s trajectory
dataset (loadable by ``imitation.data.serialize.load``) and a LeRobot v3.0 dataset (parquet +
meta), written and read with pyarrow alone; the interchange form is
:class:`mce_irl_ros.io.bag.TransitionColumns`, whatever the source (bags, J1's spec reader,
another dataset directory).

Modules: ``common`` (DatasetError, ExportReport, trajectories: cutting columns into episodes,
make_columns, atomic_dir: a directory written atomically through io.files), ``imitation``
(write_imitation / read_imitation), ``lerobot`` (write_lerobot / read_lerobot), ``dataset``
(dataset_format, read_dataset, write_dataset, read_demonstrations: bags and dataset
directories mixed, iter_dataset_records: a dataset as iter_transitions' records). The
console entry is :mod:`mce_irl_ros.cli.export_demos`.
"""
from mce_irl_ros.io.export.common import DatasetError, ExportReport, trajectories
from mce_irl_ros.io.export.dataset import (
    FORMATS,
    concat_columns,
    dataset_format,
    is_dataset_dir,
    iter_dataset_records,
    read_dataset,
    read_demonstrations,
    write_dataset,
)
from mce_irl_ros.io.export.imitation import read_imitation, write_imitation
from mce_irl_ros.io.export.lerobot import read_lerobot, write_lerobot

__all__ = ["DatasetError", "ExportReport", "trajectories", "FORMATS", "concat_columns",
           "dataset_format", "is_dataset_dir", "iter_dataset_records", "read_dataset", "read_demonstrations",
           "write_dataset", "read_imitation", "write_imitation", "read_lerobot", "write_lerobot"]
