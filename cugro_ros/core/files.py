"""Writing files so that a reader never sees half of one: a temporary file beside it, then a rename."""

from __future__ import annotations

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
