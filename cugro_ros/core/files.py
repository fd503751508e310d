"""Writing files so that a reader never sees half of one: a temporary file beside it, then a rename;
reading a JSON file that may be stored gzipped (the results archive keeps per-run files as `.json.gz`);
reading a user's YAML file with every failure one error naming it."""

from __future__ import annotations

import gzip
import json
import os
from pathlib import Path
from typing import Any


def write_json_atomic(path: str | os.PathLike, doc: Any, *, sort_keys: bool = False) -> Path:
    """Strict JSON (NaN/inf refused: clean the document first), indent 1, atomically replacing `path`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(doc, indent=1, allow_nan=False, sort_keys=sort_keys))
    os.replace(tmp, path)
    return path


def json_file(path: str | os.PathLike) -> Path | None:
    """The file that holds the JSON document `path` names: `path` itself, or else `path.gz` beside it (the
    results archive stores each run's results.json and each study's study.json gzipped); None when neither
    is a file."""
    path = Path(path)
    if path.is_file():
        return path
    gz = path.with_name(path.name + ".gz")
    return gz if path.suffix != ".gz" and gz.is_file() else None


def read_json(path: str | os.PathLike) -> Any:
    """The JSON document at `path`, read transparently from `path.gz` when only that exists, and gunzipped
    when `path` itself ends in `.gz`. A missing file raises FileNotFoundError naming `path`; a damaged
    gzip stream raises ValueError (as invalid JSON does: json.JSONDecodeError is a ValueError)."""
    found = json_file(path)
    if found is None:
        raise FileNotFoundError(f"{path}: no such file (nor {Path(path).name}.gz beside it)")
    if found.suffix == ".gz":
        try:
            text = gzip.decompress(found.read_bytes()).decode()
        except (OSError, EOFError) as exc:   # gzip.BadGzipFile is an OSError
            raise ValueError(f"{found}: not a readable gzip file ({exc})") from exc
    else:
        text = found.read_text()
    return json.loads(text)


def read_yaml(path: str | os.PathLike, what: str, error: type[ValueError] = ValueError) -> Any:
    """The YAML document (safe loader) of the `what` file at `path` (e.g. "task file"); `error` naming the file
    when it cannot be read or parsed."""
    import yaml

    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as f:
            return yaml.safe_load(f)
    except OSError as exc:
        raise error(f"cannot read {what} '{path}': {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        raise error(f"{what} '{path}' is not valid YAML: {' '.join(str(exc).split())}") from None
