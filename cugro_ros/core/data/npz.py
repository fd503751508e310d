"""One task's dataset as a single .npz file (numpy arrays, no pickle): `cugro dataset export` writes
it, the learner reads it like an .mcap file.

Arrays: obs, actions, rewards, next_obs, terminated, truncated, episode, step; scalars
behavior_return, random_return; strings spec (TaskSpec JSON) and metadata (JSON object).
"""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path

import numpy as np

from cugro_ros.core.data.dataset import Dataset, DatasetError
from cugro_ros.core.tasks import TaskSpec, TaskSpecError

ARRAYS = ("obs", "actions", "rewards", "next_obs", "terminated", "truncated", "episode", "step")


def write_npz(dataset: Dataset, path: str | os.PathLike) -> Path:
    """Write atomically (a hidden partial file, then rename); the path (suffix .npz enforced)."""
    out = Path(path)
    if out.suffix != ".npz":
        out = out.with_suffix(".npz")
    tmp = out.with_name(f".{out.name}.partial.npz")
    np.savez(tmp, **{name: getattr(dataset, name) for name in ARRAYS},
             behavior_return=np.float64(dataset.behavior_return), random_return=np.float64(dataset.random_return),
             spec=np.array(dataset.spec.to_json()), metadata=np.array(json.dumps(dataset.metadata, sort_keys=True)))
    os.replace(tmp, out)
    return out


def read_npz(path: str | os.PathLike) -> Dataset:
    """The dataset in `path`; DatasetError naming the file and the field on anything malformed."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in (*ARRAYS, "spec") if k not in z.files]
            if missing:
                raise DatasetError(f"{path}: not a dataset .npz: no {', '.join(missing)}")
            arrays = {k: z[k] for k in ARRAYS}
            spec_text = str(z["spec"])
            metadata = json.loads(str(z["metadata"])) if "metadata" in z.files else {}
            returns = {k: float(z[k]) if k in z.files else float("nan") for k in ("behavior_return", "random_return")}
    except DatasetError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:   # ValueError: pickled objects, bad JSON
        raise DatasetError(f"{path}: not a readable .npz dataset ({type(exc).__name__}: {exc})") from None
    try:
        spec = TaskSpec.from_json(spec_text)
    except (TaskSpecError, ValueError) as exc:
        raise DatasetError(f"{path}: field 'spec': {exc}") from None
    floats = {k: np.asarray(arrays[k], dtype=np.float64) for k in ("obs", "actions", "rewards", "next_obs")}
    for name, values in floats.items():
        bad = np.flatnonzero(~np.isfinite(values.reshape(len(values), -1)).all(axis=1)) if values.size else []
        if len(bad):
            raise DatasetError(f"{path}: field '{name}' is not finite in row {int(bad[0])} ({len(bad)} row(s))")
    return Dataset(spec=spec, **floats, terminated=np.asarray(arrays["terminated"], dtype=bool),
                   truncated=np.asarray(arrays["truncated"], dtype=bool),
                   episode=np.asarray(arrays["episode"], dtype=np.int64),
                   step=np.asarray(arrays["step"], dtype=np.int64),
                   metadata=metadata if isinstance(metadata, dict) else {}, **returns)
