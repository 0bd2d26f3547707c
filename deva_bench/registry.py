"""Lazy ``"module:Attr"`` references, resolved only when used."""
from __future__ import annotations

import importlib
from typing import Any

from deva_bench.errors import UsageError


def load_ref(ref: str, what: str = "entry point") -> Any:
    """Import ``module`` and return ``Attr`` for a ``"module:Attr"`` string.

    A missing module or attribute, or a module that fails to import, is a one-line UsageError
    naming ``what`` the reference is for.
    """
    if not isinstance(ref, str) or ":" not in ref:
        raise UsageError(f"bad {what} {ref!r}: expected 'module:Attr'")
    mod_name, _, attr = ref.partition(":")
    try:
        module = importlib.import_module(mod_name)
    except ModuleNotFoundError as e:
        if e.name and (mod_name == e.name or mod_name.startswith(e.name + ".")):
            raise UsageError(f"{what} {ref!r}: no module named {e.name!r}") from None
        raise UsageError(f"{what} {ref!r}: importing {mod_name} failed: {e}") from None
    except (ImportError, SyntaxError) as e:
        raise UsageError(f"{what} {ref!r}: importing {mod_name} failed: {e}") from None
    obj = module
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise UsageError(f"{what} {ref!r}: {mod_name} has no {attr}") from None
    return obj


def load_class(ref: str, base: type, what: str = "entry point") -> type:
    """``load_ref`` for a class that must subclass ``base``; checked before anything calls it."""
    obj = load_ref(ref, what)
    if not (isinstance(obj, type) and issubclass(obj, base)):
        raise UsageError(f"{what} {ref!r} is not a {base.__module__}.{base.__qualname__} subclass")
    return obj
