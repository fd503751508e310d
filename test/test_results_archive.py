"""The results archive (docs/results/): lean, and read by the tools as they read a fresh run.

Each run's results.json and each study's study.json is stored gzipped (`.json.gz`); `core.files.read_json`
reads either form, and the readers of archived files (`cugro results-compare`, `cugro results-summary`,
`benchmark-continual --aggregate-only`) go through it, so an archived entry is re-aggregated and compared
from its compressed files exactly as it was from the plain ones.
"""

from __future__ import annotations

import gzip
import json
import shutil
from pathlib import Path

import pytest

from cugro_ros.cli import main as cugro_main
from cugro_ros.core.files import json_file, read_json

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
MAX_FILE = 1_000_000          # bytes: no archived file over 1 MB
MAX_TOTAL = 8_000_000         # bytes: the whole archive under 8 MB


def _gzip(path: Path, doc) -> Path:
    path.write_bytes(gzip.compress(json.dumps(doc).encode()))
    return path


def test_read_json_reads_a_plain_file_a_gzipped_one_and_the_gzipped_one_beside_a_missing_name(tmp_path):
    doc = {"format": "x", "values": [0.1, 0.2]}
    (tmp_path / "plain.json").write_text(json.dumps(doc))
    _gzip(tmp_path / "packed.json.gz", doc)
    assert read_json(tmp_path / "plain.json") == doc
    assert read_json(tmp_path / "packed.json.gz") == doc
    assert read_json(tmp_path / "packed.json") == doc                 # only packed.json.gz exists
    assert json_file(tmp_path / "packed.json") == tmp_path / "packed.json.gz"
    assert json_file(tmp_path / "plain.json") == tmp_path / "plain.json"
    assert json_file(tmp_path / "none.json") is None
    (tmp_path / "both.json").write_text(json.dumps({"which": "plain"}))
    _gzip(tmp_path / "both.json.gz", {"which": "gz"})
    assert read_json(tmp_path / "both.json") == {"which": "plain"}     # the name given wins
    with pytest.raises(FileNotFoundError, match="none.json"):
        read_json(tmp_path / "none.json")
    (tmp_path / "bad.json.gz").write_bytes(b"not gzip at all")
    with pytest.raises(ValueError, match="bad.json.gz: not a readable gzip file"):
        read_json(tmp_path / "bad.json.gz")
    (tmp_path / "cut.json.gz").write_bytes(gzip.compress(b'{"a": [1, 2')[:-8])
    with pytest.raises(ValueError):
        read_json(tmp_path / "cut.json.gz")


def test_the_archive_is_lean_and_its_per_run_files_are_gzipped():
    files = [p for p in RESULTS.rglob("*") if p.is_file()]
    sizes = {p: p.stat().st_size for p in files}
    assert sum(sizes.values()) < MAX_TOTAL, f"docs/results/ holds {sum(sizes.values())} bytes"
    big = sorted(str(p.relative_to(ROOT)) for p, s in sizes.items() if s > MAX_FILE)
    assert not big, f"files over {MAX_FILE} bytes: {big}"
    plain = sorted(str(p.relative_to(ROOT)) for p in files
                   if p.name == "results.json" or (p.name.startswith("study") and p.suffix == ".json"))
    assert not plain, f"per-run files stored uncompressed (gzip them to .json.gz): {plain}"
    scripts = sorted(str(p.relative_to(ROOT)) for p in files if p.suffix == ".sh")
    assert not scripts, f"shell scripts in the archive (give the command in docs/experiments/ instead): {scripts}"
    for p in files:
        if p.name.endswith(".json.gz"):
            assert isinstance(read_json(p), dict), p


def test_an_archived_entry_aggregates_from_its_gzipped_runs_as_it_did_from_the_plain_ones(tmp_path):
    """`benchmark-continual --aggregate-only` over the archive's results.json.gz files (copied into a run root,
    as an entry's README says to resume one) gives the archived aggregate.json's figures."""
    from cugro_ros.core.cugro.config import load_config
    from cugro_ros.core.cugro.methods import get_method
    from cugro_ros.runs.benchmark import run_seeds

    entry = RESULTS / "halfcheetah_vel_seeds"
    archived = read_json(entry / "aggregate.json")
    seeds = [run["seed"] for run in archived["runs"]]
    for s in seeds:
        target = tmp_path / "collect_0" / f"seed_{s}"
        target.mkdir(parents=True)
        shutil.copy(entry / f"seed_{s}" / "results.json.gz", target / "results.json.gz")
    doc = run_seeds("halfcheetah_vel", 4, load_config("test"), [get_method("cugro")], tmp_path, seeds, train=False)
    again = json.loads(json.dumps(doc))
    assert again["methods"] == archived["methods"]
    # the archived aggregate predates the gap-closed interval (`gap_closed_ci95`): every figure it has is the same
    for method, figures in archived["comparisons"].items():
        assert {k: again["comparisons"][method][k] for k in figures} == figures, method
    assert json.loads((tmp_path / "aggregate.json").read_text())["runs"] == archived["runs"]


def test_results_compare_and_summary_read_gzipped_files(tmp_path, capsys):
    base, variant = RESULTS / "halfcheetah_vel_seeds", RESULTS / "halfcheetah_vel_replay100_seeds"
    assert cugro_main(["results-compare", str(base), str(variant), "--json", str(tmp_path / "plain.json")]) == 0
    plain_out = capsys.readouterr().out
    packed = tmp_path / "packed"
    packed.mkdir()
    _gzip(packed / "aggregate.json.gz", read_json(variant / "aggregate.json"))
    assert cugro_main(["results-compare", str(base), str(packed), "--json", str(tmp_path / "gz.json")]) == 0
    assert capsys.readouterr().out.replace(str(packed / "aggregate.json"), str(variant / "aggregate.json")) \
        == plain_out.replace(f"comparison: {tmp_path / 'plain.json'}", f"comparison: {tmp_path / 'gz.json'}")
    assert read_json(tmp_path / "gz.json")["metrics"] == read_json(tmp_path / "plain.json")["metrics"]

    summary = _gzip(tmp_path / "summary.json.gz", read_json(RESULTS / "summary.json"))
    assert cugro_main(["results-summary", "--summary", str(summary), "--shipped", "cpu",
                       "--readme", str(ROOT / "README.md"), "--check"]) == 0
