"""'module:attribute' references that files and messages name (a family's reward or env factory, a mapping's
reward function): refused before anything is imported when they name the standard library or a private
name, imported only when used, and every failure one ValueError naming where the reference was given."""

from __future__ import annotations

import importlib
import inspect
import sys
from typing import Any


def check_importable_name(ref: str, where: str, key: str, error: type[ValueError] = ValueError) -> str:
    """`ref` unless it names the standard library or a private module or attribute (`error`, naming `where`)."""
    module, _, attribute = ref.partition(":")
    top = module.split(".")[0]
    if top in sys.stdlib_module_names or top == "builtins":
        raise error(f"{where}: {key} '{ref}' names the standard library; its code must come from its own module")
    if any(part.startswith("_") for part in (*module.split("."), *attribute.split("."))):
        raise error(f"{where}: {key} '{ref}' names a private module or attribute")
    return ref


def import_reference(ref: str, where: str, error: type[ValueError] = ValueError, *, classes: bool = False,
                     missing_hint: str = "") -> Any:
    """The Python function (or, with `classes`, class) `ref` names; `error` naming `where` when it cannot be."""
    module_name, _, attribute = ref.partition(":")
    try:
        obj: Any = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        raise error(f"{where} cannot be imported: no module named '{exc.name}'{missing_hint}") from None
    except Exception as exc:  # noqa: BLE001 - a user module failing at import is reported, not raised through
        raise error(f"{where}: importing {module_name} failed: {type(exc).__name__}: {exc}") from None
    for part in attribute.split("."):
        if not hasattr(obj, part):
            raise error(f"{where}: module {module_name} has no attribute '{attribute}'")
        obj = getattr(obj, part)
    if not (inspect.isfunction(obj) or (classes and inspect.isclass(obj))):
        raise error(f"{where} must be {'a function or a class' if classes else 'a function'}, "
                    f"got {type(obj).__name__}")
    return obj
