"""Recovery of files whose writer stopped before finishing: every complete chunk comes back, the
loss is at most the open chunk, damaged chunks stop the recovery, and the CLI drives it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cugro_ros.cli import main as cugro
from cugro_ros.core.data import cdr
from cugro_ros.core.data.dataset import DatasetError
from cugro_ros.core.data.dataset_format import DatasetWriter
from cugro_ros.core.data.mcap_io import dataset_info, read_dataset, recover_file
from cugro_ros.core.tasks import TaskSpec, reference_tasks
from cugro_ros.core.transition import TransitionLayout

SPEC = reference_tasks("walker_params", 1)[0]
LAYOUT = TransitionLayout(17, 6)


def vectors(n: int) -> np.ndarray:
    v = np.random.default_rng(1).standard_normal((n, LAYOUT.width))
    o = LAYOUT.offsets
    v[:, o["seq"]] = np.arange(n)
    v[:, o["episode"]] = np.arange(n) // 40
    v[:, o["step"]] = np.arange(n) % 40
    v[:, o["terminated"]] = 0
    v[:, o["truncated"]] = (np.arange(n) % 40) == 39
    return v


def killed_file(path: Path, n: int, chunk: int, compression: str = "zstd") -> np.ndarray:
    """A recorder-like file abandoned after n transitions (the open chunk never reaches the disk)."""
    v = vectors(n)
    w = DatasetWriter(path, SPEC, chunk_transitions=chunk, compression=compression, source="recorder")
    w.write_task()
    rows = cdr.encode_transitions(cdr.transition_cdr(LAYOUT), v)
    for at in range(0, n, 37):  # arrivals in small batches, as the recorder's writer thread sees them
        w.write_raw([r.tobytes() for r in rows[at:at + 37]], list(range(at, min(n, at + 37))))
    w.set_returns(55.0, -5.0)
    w.abandon()
    return v


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_every_complete_chunk_comes_back(tmp_path: Path, compression: str):
    chunk, n = 64, 1000
    v = killed_file(tmp_path / "k.mcap", n, chunk, compression)
    report = recover_file(tmp_path / "k.mcap")
    assert not report.was_finished and "without a footer" in report.stopped_because
    kept = (n + 1) // chunk * chunk - 1  # the task message is the first message of chunk 1
    assert report.transitions == kept and n - kept <= chunk
    ds = read_dataset(report.output)
    np.testing.assert_array_equal(ds.obs, v[:kept, LAYOUT.offsets["obs"]:LAYOUT.offsets["obs"] + 17])
    np.testing.assert_array_equal(ds.truncated, v[:kept, LAYOUT.offsets["truncated"]].astype(bool))
    assert ds.spec == SPEC
    info = dataset_info(report.output)
    assert info["compression"] == [compression]
    assert info["metadata"]["cugro_task"]["source"] == "recorder"
    assert info["metadata"]["cugro_recovery"]["recovered_from"] == str(tmp_path / "k.mcap")
    assert info["metadata"]["cugro_dataset"]["recovered"] is True


def test_cut_inside_a_chunk(tmp_path: Path):
    killed_file(tmp_path / "k.mcap", 500, 100)
    data = (tmp_path / "k.mcap").read_bytes()
    (tmp_path / "k.mcap").write_bytes(data[:-3000])  # the last chunk on disk is cut
    report = recover_file(tmp_path / "k.mcap")
    assert "cut inside a record" in report.stopped_because
    assert report.transitions == 400 - 1  # chunks 1-4 of the 5 that were on disk


def test_damaged_chunk_stops_the_recovery(tmp_path: Path):
    killed_file(tmp_path / "k.mcap", 500, 100, compression="none")
    data = bytearray((tmp_path / "k.mcap").read_bytes())
    at = data.rfind(b"next_obs")  # inside the last chunk on disk (uncompressed)
    data[at] ^= 0x20
    (tmp_path / "k.mcap").write_bytes(bytes(data))
    report = recover_file(tmp_path / "k.mcap")
    assert "damaged" in report.stopped_because and report.transitions == 400 - 1


def test_finished_file_is_rewritten_as_it_is(tmp_path: Path):
    w = DatasetWriter(tmp_path / "f.mcap", SPEC, chunk_transitions=50)
    w.write_task()
    w.write_rows(cdr.encode_transitions(cdr.transition_cdr(LAYOUT), vectors(120)), np.arange(120))
    w.set_returns(3.0, 1.0)
    w.finish()
    report = recover_file(tmp_path / "f.mcap", tmp_path / "g.mcap")
    assert report.was_finished and report.transitions == 120 and report.stopped_because == ""
    a, b = read_dataset(tmp_path / "f.mcap"), read_dataset(tmp_path / "g.mcap")
    np.testing.assert_array_equal(a.obs, b.obs)
    assert (b.behavior_return, b.random_return) == (3.0, 1.0)
    with pytest.raises(FileExistsError):
        recover_file(tmp_path / "f.mcap", tmp_path / "g.mcap")


def test_not_mcap_cannot_be_recovered(tmp_path: Path):
    (tmp_path / "x.mcap").write_text("hello")
    with pytest.raises(DatasetError, match=r"x\.mcap is not an MCAP file"):
        recover_file(tmp_path / "x.mcap")


def test_cli_recover_in_place_and_info(tmp_path: Path, capsys):
    killed_file(tmp_path / "k.mcap", 260, 50)
    assert cugro(["dataset", "info", str(tmp_path / "k.mcap")]) == 1
    assert "cugro dataset recover" in capsys.readouterr().err
    assert cugro(["dataset", "recover", "--in-place", str(tmp_path / "k.mcap")]) == 0
    out = capsys.readouterr().out
    assert "kept 249 transitions from 5 complete chunks" in out
    assert cugro(["dataset", "info", "--check", str(tmp_path / "k.mcap")]) == 0
    out = capsys.readouterr().out
    assert "transitions   249" in out and "(recovered)" in out and "read 249 transitions: ok" in out
    assert not list(tmp_path.glob(".*partial*"))


def test_cli_info_names_each_bad_file_once_and_goes_on(tmp_path: Path, capsys):
    (tmp_path / "text.mcap").write_text("root:x:0:0\n")
    killed_file(tmp_path / "k.mcap", 260, 50)
    missing = tmp_path / "missing.mcap"
    assert cugro(["dataset", "info", str(missing), str(tmp_path / "text.mcap"), str(tmp_path / "k.mcap")]) == 1
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 3 and all(line.startswith("cugro dataset info: ") for line in lines), lines
    for line, name in zip(lines, ["missing.mcap", "text.mcap", "k.mcap"], strict=True):
        path = str(tmp_path / name)
        assert path in line and f"{path}: {path}" not in line, line   # once as the subject (k: also in its hint)
    assert "cugro dataset recover" in lines[2]


def test_cli_export_npz(tmp_path: Path):
    w = DatasetWriter(tmp_path / "f.mcap", SPEC)
    w.write_task()
    w.write_rows(cdr.encode_transitions(cdr.transition_cdr(LAYOUT), vectors(80)), np.arange(80))
    w.set_returns(7.0, -1.0)
    w.finish()
    assert cugro(["dataset", "export", str(tmp_path / "f.mcap"), "-o", str(tmp_path / "f.npz")]) == 0
    a = read_dataset(tmp_path / "f.mcap")
    with np.load(tmp_path / "f.npz", allow_pickle=False) as b:
        for name in ("obs", "actions", "rewards", "next_obs", "terminated", "truncated", "episode", "step"):
            np.testing.assert_array_equal(getattr(a, name), b[name])
        assert TaskSpec.from_json(str(b["spec"])) == SPEC and float(b["behavior_return"]) == 7.0
    # the learner reads the export as it reads the .mcap: same arrays, spec and returns
    from cugro_ros.core.cugro.datasets import load_task_dataset

    c = load_task_dataset(tmp_path / "f.npz")
    for name in ("obs", "actions", "rewards", "next_obs", "terminated", "truncated", "episode", "step"):
        np.testing.assert_array_equal(getattr(a, name), getattr(c, name))
    assert c.spec == SPEC and (c.behavior_return, c.random_return) == (7.0, -1.0)


def test_a_bad_npz_dataset_is_named_with_its_problem(tmp_path: Path):
    from cugro_ros.core.cugro.datasets import load_task_dataset
    from cugro_ros.core.data.npz import ARRAYS

    (tmp_path / "junk.npz").write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(DatasetError, match=r"junk\.npz: not a readable \.npz dataset"):
        load_task_dataset(tmp_path / "junk.npz")
    np.savez(tmp_path / "partial.npz", obs=np.zeros((2, 3)))
    with pytest.raises(DatasetError, match=r"partial\.npz: not a dataset \.npz: no actions"):
        load_task_dataset(tmp_path / "partial.npz")
    good = {k: np.zeros((4, 3)) if k in ("obs", "next_obs", "actions") else np.zeros(4) for k in ARRAYS}
    np.savez(tmp_path / "pickled.npz", **good, spec=np.array([{"a": 1}], dtype=object))
    with pytest.raises(DatasetError, match=r"pickled\.npz: not a readable \.npz dataset"):
        load_task_dataset(tmp_path / "pickled.npz")
    good["rewards"] = np.array([0.0, np.nan, 0.0, 0.0])
    np.savez(tmp_path / "nan.npz", **good, spec=np.array(SPEC.to_json()))
    with pytest.raises(DatasetError, match=r"nan\.npz: field 'rewards' is not finite in row 1"):
        load_task_dataset(tmp_path / "nan.npz")
