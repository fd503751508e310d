"""A checkpoint's manifest cannot name files outside its directory (issue 11, item 5).

The directory of a checkpoint announcement is confined to the roots (runs/paths.py), but its
manifest.json names the weight files: `../../outside/behavior.pt`, an absolute path or a symlinked
weight file would make every loader open a file elsewhere. Each hostile copy of a real checkpoint is
refused by the loaders (read_manifest, read_weights, read_arrays, CuGROPolicy.from_checkpoint) and by
the path rule of the nodes (`manifest_escape`); the untouched checkpoint still passes.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from cugro_ros.core.cugro import checkpoint as ckpt
from cugro_ros.core.cugro.checkpoint import CheckpointError
from cugro_ros.core.cugro.config import load_config
from cugro_ros.core.cugro.policy import CuGROPolicy
from cugro_ros.core.cugro.rollouts import scripted_dataset
from cugro_ros.core.tasks import reference_tasks
from cugro_ros.runs import paths
from cugro_ros.runs.trainer import ContinualTrainer

TINY = {"behavior.steps": 5, "state.steps": 5, "critic.steps": 5}


@pytest.fixture(scope="module")
def real(tmp_path_factory) -> Path:
    """A real 1-task checkpoint trained for a few steps at the `test` profile."""
    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("real")
    spec = reference_tasks("halfcheetah_vel", 1, horizon=20)[0]
    ContinualTrainer(load_config("test", TINY), "cugro", out, final=False).run([scripted_dataset(spec, 60, seed=0)])
    return out / "task_00"


@pytest.fixture
def layout(real, tmp_path) -> tuple[Path, Path]:
    """(root, outside): the allowed root holds a copy of the checkpoint as `good/`; `outside/` (a sibling
    of the root) holds a copy of its weights, so a loader that followed a hostile manifest would succeed."""
    root, outside = tmp_path / "root", tmp_path / "outside"
    shutil.copytree(real, root / "good")
    shutil.copytree(real, outside)
    return root, outside


def _set_file(path: Path, name: str, file: str) -> None:
    manifest = json.loads((path / "manifest.json").read_text())
    manifest["files"][name]["file"] = file
    (path / "manifest.json").write_text(json.dumps(manifest))


def _hostile(layout, case: str) -> tuple[Path, str]:
    """A copy of the good checkpoint inside the root whose behavior weights are elsewhere: (dir, file named)."""
    root, outside = layout
    path = root / case
    shutil.copytree(root / "good", path)
    if case == "dotdot_outside":        # root/dotdot_outside/../../outside/behavior.pt: outside the root
        file = "../../outside/behavior.pt"
        assert (path / file).resolve() == (outside / "behavior.pt").resolve()
        _set_file(path, "behavior", file)
    elif case == "absolute":
        file = str(outside / "behavior.pt")
        _set_file(path, "behavior", file)
    elif case == "symlink":             # the manifest is the writer's; the file is a link out
        file = "behavior.pt"
        (path / file).unlink()
        (path / file).symlink_to(outside / "behavior.pt")
    elif case == "dotdot_inside":       # resolves back to its own file, still refused: no normalising
        file = f"../{case}/behavior.pt"
        assert (path / file).resolve() == (path / "behavior.pt").resolve()
        _set_file(path, "behavior", file)
    else:
        raise AssertionError(case)
    return path, file


HOSTILE = ["dotdot_outside", "absolute", "symlink", "dotdot_inside"]


def test_the_untouched_checkpoint_passes(layout):
    root, _ = layout
    good = root / "good"
    manifest = ckpt.read_manifest(good)
    assert set(manifest["files"]) == {"behavior", "state", "critic"}
    assert ckpt.read_weights(good, manifest, "behavior")
    assert paths.complete_checkpoint("good", [root]) == good.resolve()
    assert CuGROPolicy.from_checkpoint(good).learner.num_tasks == 1


def test_a_phase_checkpoint_with_replay_arrays_passes(tmp_path):
    """The writers' own entries (`<name>.pt`, `replay.npz`) are plain file names."""
    path = ckpt.write_checkpoint(tmp_path / "task_00.partial", {"kind": "partial"},
                                 {"behavior": {"w": torch.zeros(2, 3)}}, {"obs": np.zeros((4, 2))})
    manifest = ckpt.read_manifest(path)
    assert {e["file"] for e in manifest["files"].values()} == {"behavior.pt", "replay.npz"}
    assert ckpt.read_weights(path, manifest, "behavior")["w"].shape == (2, 3)
    assert ckpt.read_arrays(path, manifest)["obs"].shape == (4, 2)


@pytest.mark.parametrize("case", HOSTILE)
def test_the_loaders_refuse_a_manifest_naming_a_file_elsewhere(layout, case):
    path, file = _hostile(layout, case)
    named = re.escape(f"files['behavior'] = {file!r}")
    with pytest.raises(CheckpointError, match=named):
        ckpt.read_manifest(path)
    # read_weights checks on its own too, whoever read the manifest
    manifest = json.loads((path / "manifest.json").read_text())
    with pytest.raises(CheckpointError, match=named):
        ckpt.read_weights(path, manifest, "behavior")
    with pytest.raises(CheckpointError, match=named):
        CuGROPolicy.from_checkpoint(path)


@pytest.mark.parametrize("case", HOSTILE)
def test_the_path_rule_refuses_it_as_manifest_escape(layout, case):
    root, _ = layout
    path, file = _hostile(layout, case)
    with pytest.raises(paths.PathRefused, match=re.escape(repr(file))) as caught:
        paths.complete_checkpoint(path.name, [root])
    assert caught.value.reason == "manifest_escape" and "manifest_escape" in paths.REASONS
    with pytest.raises(paths.PathRefused) as caught:
        paths.check_complete_checkpoint(path.resolve())
    assert caught.value.reason == "manifest_escape"


def test_read_arrays_refuses_a_replay_file_elsewhere(tmp_path):
    path = ckpt.write_checkpoint(tmp_path / "task_00.partial", {"kind": "partial"},
                                 {"behavior": {"w": torch.zeros(1)}}, {"obs": np.zeros(2)})
    outside = tmp_path / "replay.npz"
    shutil.copy(path / "replay.npz", outside)
    manifest = json.loads((path / "manifest.json").read_text())
    manifest["files"]["replay"]["file"] = str(outside)
    with pytest.raises(CheckpointError, match=r"files\['replay'\] .* is an absolute path"):
        ckpt.read_arrays(path, manifest)


@pytest.mark.parametrize(("entry", "rule"), [
    ({"file": ""}, "is not a non-empty file name"),
    ({"file": "behavior\x00.pt"}, "without NUL"),
    ({"file": 3}, "is not a non-empty file name"),
    (None, "is not a non-empty file name"),
    ({"file": "/etc/hostname"}, "is an absolute path"),
    ({"file": "../behavior.pt"}, "contains '..'"),
    ({"file": "sub/behavior.pt"}, "is not a plain file name"),
    ({"file": "."}, "is not a plain file name"),
])
def test_manifest_file_rules(tmp_path, entry, rule):
    where = rf"checkpoint {re.escape(str(tmp_path))}: manifest entry files\['behavior'\]"
    with pytest.raises(CheckpointError, match=rf"{where} = .* {rule}"):
        ckpt.manifest_file(tmp_path, "behavior", entry)


def test_a_symlink_to_a_file_inside_the_checkpoint_passes(tmp_path):
    (tmp_path / "behavior.v2.pt").write_bytes(b"")
    (tmp_path / "behavior.pt").symlink_to("behavior.v2.pt")
    assert ckpt.manifest_file(tmp_path, "behavior", {"file": "behavior.pt"}) == tmp_path / "behavior.pt"
