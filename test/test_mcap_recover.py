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


def finished_file(path: Path, n: int, chunk: int) -> bytes:
    """A finished file of n transitions in chunks of `chunk` messages; returns its bytes. Its cugro_dataset
    record (n transitions, seq 0..n-1) is written before its last chunk, so a cut there leaves it whole."""
    w = DatasetWriter(path, SPEC, chunk_transitions=chunk)
    w.write_task()
    w.write_rows(cdr.encode_transitions(cdr.transition_cdr(LAYOUT), vectors(n)), np.arange(n))
    w.set_returns(3.0, 1.0)
    w.finish()
    return path.read_bytes()


def chunk_spans(data: bytes) -> list[tuple[int, int]]:
    """(start, end) byte offsets of the chunk records of an MCAP file, in file order."""
    import io

    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    f = io.BytesIO(data)
    spans, at = [], 0
    for record in StreamReader(f, emit_chunks=True).records:
        if isinstance(record, Chunk):
            spans.append((at, f.tell()))
        at = f.tell()
    return spans


def test_cut_inside_the_only_chunk_is_refused(tmp_path: Path, capsys):
    src = tmp_path / "one.mcap"
    data = finished_file(src, 400, 1000)
    (start, end), = chunk_spans(data)
    assert data.find(b"cugro_dataset") < start   # the record saying 400 transitions survives the cut
    cut = data[:(start + end) // 2]
    src.write_bytes(cut)
    with pytest.raises(DatasetError, match=r"one\.mcap: nothing to recover.*no complete transition"):
        recover_file(src)
    assert cugro(["dataset", "recover", str(src)]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(src) in err and "nothing to recover" in err, err
    assert cugro(["dataset", "recover", "--in-place", str(src)]) == 1
    assert src.read_bytes() == cut   # the source is left as it was
    assert sorted(p.name for p in tmp_path.iterdir()) == ["one.mcap"]   # no output, no partial file


@pytest.mark.parametrize("keep", [0, 1], ids=["after_header", "after_task_record"])
def test_cut_before_the_first_chunk_is_refused(tmp_path: Path, capsys, keep: int):
    data = finished_file(tmp_path / "f.mcap", 400, 100)
    header_end = 8 + 9 + int.from_bytes(data[9:17], "little")   # magic, then the header record
    (tmp_path / "k.mcap").write_bytes(data[:[header_end, chunk_spans(data)[0][0]][keep]])
    assert cugro(["dataset", "recover", str(tmp_path / "k.mcap")]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(tmp_path / "k.mcap") in err and "nothing to recover" in err, err
    assert not (tmp_path / "k.recovered.mcap").exists() and not list(tmp_path.glob(".*partial*"))


def test_no_complete_transition_is_refused(tmp_path: Path):
    """A killed recorder whose only closed chunk holds the task message: nothing to learn from, refused."""
    w = DatasetWriter(tmp_path / "k.mcap", SPEC, chunk_transitions=100, source="recorder")
    w.write_task()
    w.flush()                                                  # flush_period_s closed the chunk
    rows = cdr.encode_transitions(cdr.transition_cdr(LAYOUT), vectors(50))
    w.write_raw([r.tobytes() for r in rows], list(range(50)))  # the open chunk, lost
    w.abandon()
    with pytest.raises(DatasetError, match=r"k\.mcap: nothing to recover.*no complete transition"):
        recover_file(tmp_path / "k.mcap")
    assert not (tmp_path / "k.recovered.mcap").exists()


@pytest.mark.parametrize("cut_chunk", [1, 4], ids=["second_chunk", "last_chunk"])
def test_cut_inside_a_later_chunk_describes_what_is_kept(tmp_path: Path, capsys, cut_chunk: int):
    src = tmp_path / "many.mcap"
    data = finished_file(src, 400, 100)    # 5 chunks: task + 99, 100, 100, 100, 1 transitions
    spans = chunk_spans(data)
    assert len(spans) == 5
    start, end = spans[cut_chunk]
    src.write_bytes(data[:start + (end - start) // 2])
    kept = 100 * cut_chunk - 1
    report = recover_file(src)
    assert report.transitions == kept and report.chunks == cut_chunk
    record = dataset_info(report.output)["metadata"]["cugro_dataset"]
    assert (record["transitions"], record["first_seq"], record["last_seq"]) == (kept, 0, kept - 1)
    assert record["recovered"] is True and record["seq_gaps"] == 0
    ds = read_dataset(report.output)
    assert len(ds) == kept and ds.metadata["per_file"][0]["seq_range"] == [0, kept - 1]
    assert ds.metadata["per_file"][0]["recovered"] is True
    assert cugro(["dataset", "info", "--check", report.output]) == 0
    out = capsys.readouterr().out
    assert f"transitions   {kept} " in out and f"seq           0..{kept - 1} " in out and "(recovered)" in out
    assert f"read {kept} transitions: ok" in out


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
