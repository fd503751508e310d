"""One task's `Dataset` as a Minari dataset (minari 0.5.4, its default HDF5 storage).

`cugro dataset export --format minari --output NAMESPACE/NAME-vN FILE...` calls `export_minari`.

Mapping (docs/datasets.md, "Minari export"): the transitions are cut into episodes in their
order (a new episode where the episode id changes, after a terminated/truncated transition, or
where a transition does not continue the previous one: step + 1 and obs == previous next_obs);
an episode of T transitions becomes `observations` (T + 1 rows: its T obs, then the last
next_obs), `actions`, `rewards`, `terminations`, `truncations` (T each), float64 and bool as read.

Incomplete episodes (a last transition with neither flag: a recording stopped mid-episode, a
gap in the stream) are exported with their last step marked truncated, listed in the dataset
metadata (`cugro_export.truncated_by_export`) and in the episode's metadata
(`cugro_truncated_by_export`), and returned as warnings; they are never dropped.

Non-finite values are refused (DatasetError naming the file and the transition) before anything
is written; so are a malformed id and an id that already exists. A failed write removes the
partial dataset directory.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cugro_ros.core.data.dataset import Dataset, DatasetError
from cugro_ros.core.finite import finite_or_none
from cugro_ros.core.version import __version__

if TYPE_CHECKING:
    import gymnasium as gym

ROOT_ENV = "MINARI_DATASETS_PATH"   # Minari's datasets root; unset: ~/.minari/datasets
ID_EXAMPLE = "cugro/halfcheetah_vel-task000-v0"
INSTALL_HINT = "pip install minari==0.5.4 h5py==3.16.0 (requirements.txt)"


class MinariExportError(ValueError):
    """The export cannot start: a malformed dataset id, or minari is not installed."""


@dataclass(frozen=True)
class EpisodeSlice:
    """Rows [start, stop) of the dataset; `incomplete` says why its last row has no flag ('' if it has one)."""

    start: int
    stop: int
    incomplete: str = ""

    def __len__(self) -> int:
        return self.stop - self.start


@dataclass
class MinariExport:
    dataset_id: str
    path: Path                       # the dataset's directory (ROOT/NAMESPACE/NAME-vN)
    episodes: int
    transitions: int
    warnings: list[str] = field(default_factory=list)


def validate_dataset_id(dataset_id: str) -> tuple[str, str, int]:
    """(namespace, name, version) of an id NAMESPACE/NAME-vN (Minari's own parser); MinariExportError otherwise."""
    parse = _minari().dataset.minari_dataset.parse_dataset_id
    try:
        namespace, name, version = parse(dataset_id)
    except (ValueError, TypeError):      # TypeError: Minari's parser on an id without -vN
        namespace, name, version = None, "", None
    if namespace is None or version is None or not name:
        raise MinariExportError(f"'{dataset_id}' is not a Minari dataset id: expected NAMESPACE/NAME-vVERSION, "
                                f"e.g. {ID_EXAMPLE} (letters, digits, '-' and '_'; the namespace may contain '/')")
    return namespace, name, version


def row_source(dataset: Dataset, row: int) -> tuple[str, int]:
    """(file, transition index in that file) of a dataset row, from read_dataset's `per_file` counts."""
    offset = 0
    for part in dataset.metadata.get("per_file", []):
        count = int(part.get("transitions", 0))
        if row < offset + count:
            return str(part.get("path", "?")), row - offset
        offset += count
    files = dataset.metadata.get("files") or []
    return (str(files[0]) if len(files) == 1 else "the dataset"), row


def check_finite(dataset: Dataset) -> None:
    """DatasetError naming the file and transition of the first NaN/inf in obs, actions, rewards or next_obs."""
    for name in ("obs", "actions", "rewards", "next_obs"):
        values = np.asarray(getattr(dataset, name))
        bad = np.flatnonzero(~np.isfinite(values.reshape(len(values), -1)).all(axis=1))
        if len(bad):
            where, k = row_source(dataset, int(bad[0]))
            row = np.atleast_1d(values[bad[0]])
            raise DatasetError(f"{where}: transition {k} has {name}={float(row[~np.isfinite(row)][0])!r} "
                               f"({len(bad)} row(s) with NaN/inf): a Minari dataset must hold finite values; "
                               "nothing was written")


def split_episodes(dataset: Dataset) -> list[EpisodeSlice]:
    """The dataset's episodes in order; see the module docstring for where one ends."""
    n = len(dataset)
    if n == 0:
        raise DatasetError("the dataset holds no transitions: nothing to export")
    done = dataset.terminated | dataset.truncated
    new_id = dataset.episode[1:] != dataset.episode[:-1]
    jump = (dataset.step[1:] != dataset.step[:-1] + 1) | ~(dataset.next_obs[:-1] == dataset.obs[1:]).all(axis=1)
    gap = ~new_id & ~done[:-1] & jump
    starts = [0, *(np.flatnonzero(done[:-1] | new_id | gap) + 1).tolist()]
    episodes = []
    for start, stop in zip(starts, [*starts[1:], n], strict=True):
        last = stop - 1
        reason = ""
        if not done[last]:
            ep = int(dataset.episode[last])
            where, k = row_source(dataset, last)
            if stop == n:
                reason = f"the last episode (id {ep}) has no terminal or truncation flag: the recording stopped " \
                         "mid-episode"
            elif gap[last]:
                reason = f"episode {ep} is broken after {where} transition {k} (the next transition does not " \
                         "continue it: step or obs jump)"
            else:
                reason = f"episode {ep} ends at {where} transition {k} without a terminal or truncation flag"
        episodes.append(EpisodeSlice(start, stop, reason))
    return episodes


def export_minari(dataset: Dataset, dataset_id: str, *, root: str | os.PathLike | None = None,
                  algorithm_name: str | None = None, author: str | None = None, author_email: str | None = None,
                  code_permalink: str | None = None) -> MinariExport:
    """Write `dataset` as the Minari dataset `dataset_id` under `root` (default: $MINARI_DATASETS_PATH, else
    Minari's ~/.minari/datasets). `algorithm_name` defaults to the behavior agent of the files (if recorded).

    Raises MinariExportError (bad id, no minari), DatasetError (non-finite values, dims that disagree with
    the task's env), FileExistsError (the id exists: Minari never overwrites a dataset).
    """
    validate_dataset_id(dataset_id)
    check_finite(dataset)
    episodes = split_episodes(dataset)
    observation_space, action_space = task_spaces(dataset)
    provenance = source_provenance(dataset)
    if algorithm_name is None:
        agents = sorted({f["agent"] for f in provenance if f.get("agent")})
        algorithm_name = "+".join(agents) if agents else None
    minari = _minari()
    truncations = dataset.truncated.copy()
    notes = []
    for i, ep in enumerate(episodes):
        if ep.incomplete:
            truncations[ep.stop - 1] = True
            notes.append(f"episode {i} ({len(ep)} steps) exported with its last step marked truncated: "
                         f"{ep.incomplete}")
    buffers = [minari.data_collector.EpisodeBuffer(
        id=i, observations=np.concatenate([dataset.obs[ep.start:ep.stop], dataset.next_obs[ep.stop - 1:ep.stop]]),
        actions=dataset.actions[ep.start:ep.stop], rewards=dataset.rewards[ep.start:ep.stop],
        terminations=dataset.terminated[ep.start:ep.stop], truncations=truncations[ep.start:ep.stop], infos={},
    ) for i, ep in enumerate(episodes)]
    spec = dataset.spec
    with _datasets_root(root):
        path = Path(minari.storage.datasets_root_dir.get_dataset_path(dataset_id))
        if path.exists():
            raise FileExistsError(f"{path}: the Minari dataset {dataset_id} already exists (Minari never overwrites "
                                  f"a dataset): delete it (`minari delete {dataset_id}`) or choose another version")
        try:
            with warnings.catch_warnings():   # the "X is set to None" advice for fields we have no value for
                warnings.filterwarnings("ignore", category=UserWarning, module=r"minari\.")
                created = minari.create_dataset_from_buffers(
                    dataset_id, buffers, algorithm_name=algorithm_name, author=author, author_email=author_email,
                    code_permalink=code_permalink, observation_space=observation_space, action_space=action_space,
                    description=_description(dataset, episodes, provenance), data_format="hdf5", jpeg_encoding=False)
            storage = created.storage
            extra: dict[str, Any] = {
                "cugro_task_spec": spec.to_dict(),
                "cugro_source": {"format": "cugro_ros MCAP dataset", "files": provenance,
                                 "behavior_return": finite_or_none(dataset.behavior_return),
                                 "random_return": finite_or_none(dataset.random_return)},
                "cugro_export": {"exporter": f"cugro_ros {__version__}", "transitions": len(dataset),
                                 "episodes": len(episodes),
                                 "truncated_by_export": [i for i, ep in enumerate(episodes) if ep.incomplete]},
            }
            if math.isfinite(dataset.random_return) and math.isfinite(dataset.behavior_return):
                # minari.get_normalized_score: (r - min) / (max - min), the normalisation the learner reports
                extra.update(ref_min_score=float(dataset.random_return), ref_max_score=float(dataset.behavior_return))
            storage.update_metadata(extra)
            storage.update_episode_metadata([_episode_metadata(dataset, ep) for ep in episodes])
        except BaseException:
            shutil.rmtree(path, ignore_errors=True)
            raise
    return MinariExport(dataset_id, path, len(episodes), len(dataset), notes)


def task_spaces(dataset: Dataset) -> tuple[gym.spaces.Box, gym.spaces.Box]:
    """Observation and action Boxes with the task env's bounds and shape, dtype float64 (the data's dtype)."""
    import gymnasium as gym

    from cugro_ros.core.tasks import make_env

    env = make_env(dataset.spec)
    try:
        spaces = []
        for what, space, dim in (("observation", env.observation_space, dataset.obs_dim),
                                 ("action", env.action_space, dataset.act_dim)):
            if not isinstance(space, gym.spaces.Box) or space.shape != (dim,):
                raise DatasetError(f"{_files_text(dataset)}: {what}s have {dim} dims, the task's env "
                                   f"{dataset.spec.env_id} has the {what} space {space}")
            spaces.append(gym.spaces.Box(space.low.astype(np.float64), space.high.astype(np.float64), (dim,),
                                         np.float64))
    finally:
        env.close()
    return spaces[0], spaces[1]


def source_provenance(dataset: Dataset) -> list[dict[str, Any]]:
    """Per source file: its name, transitions, writer/source, recovered, and the collection agent (if recorded)."""
    from cugro_ros.core.data.dataset_reader import dataset_info

    out = []
    for part in dataset.metadata.get("per_file", []):
        path = str(part.get("path", ""))
        entry: dict[str, Any] = {"name": Path(path).name, "transitions": int(part.get("transitions", 0)),
                                 "seq_range": part.get("seq_range"), "seq_gaps": part.get("seq_gaps"),
                                 "writer": part.get("writer"), "source": part.get("source"),
                                 "recovered": part.get("recovered"),
                                 "behavior_return": finite_or_none(part.get("behavior_return")),
                                 "random_return": finite_or_none(part.get("random_return"))}
        try:
            user = dataset_info(path)["metadata"].get("cugro_dataset", {}).get("user_metadata", {})
        except (DatasetError, OSError):
            user = {}
        if isinstance(user, dict):
            entry.update({k: user[k] for k in ("agent", "profile", "seed") if k in user})
        out.append(entry)
    return out


def _episode_metadata(dataset: Dataset, ep: EpisodeSlice) -> dict[str, Any]:
    where, k = row_source(dataset, ep.start)
    return {"cugro_episode": int(dataset.episode[ep.start]), "cugro_first_step": int(dataset.step[ep.start]),
            "cugro_source_file": Path(where).name, "cugro_source_transition": k,
            "cugro_truncated_by_export": bool(ep.incomplete)}


def _description(dataset: Dataset, episodes: list[EpisodeSlice], provenance: list[dict[str, Any]]) -> str:
    spec = dataset.spec
    names = ", ".join(f["name"] for f in provenance) or "arrays"
    text = (f"cugro_ros dataset of task {spec.describe()} (family {spec.family}, index {spec.index}, env "
            f"{spec.env_id}, horizon {spec.horizon}): {len(dataset)} transitions in {len(episodes)} episodes from "
            f"{names}; behavior return {dataset.behavior_return:g}, random return {dataset.random_return:g}.")
    cut = sum(1 for ep in episodes if ep.incomplete)
    if cut:
        text += f" {cut} incomplete episode(s) exported with the last step marked truncated."
    return text


def _files_text(dataset: Dataset) -> str:
    files = dataset.metadata.get("files") or []
    return ", ".join(str(f) for f in files) or "the dataset"


@contextlib.contextmanager
def _datasets_root(root: str | os.PathLike | None) -> Iterator[None]:
    """Minari reads its root from the environment at each call: set it for the export, then restore it."""
    if root is None:
        yield
        return
    old = os.environ.get(ROOT_ENV)
    os.environ[ROOT_ENV] = str(Path(root).expanduser().resolve())
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(ROOT_ENV, None)
        else:
            os.environ[ROOT_ENV] = old


def _minari() -> Any:
    try:
        import h5py  # noqa: F401  (minari's default HDF5 storage; without it minari fails mid-write)
        import minari
        import minari.dataset.minari_dataset
        import minari.storage.datasets_root_dir
    except ImportError as exc:
        raise MinariExportError(f"the Minari export needs the minari package ({exc}): {INSTALL_HINT}") from None
    return minari
