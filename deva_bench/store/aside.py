"""Keeping an earlier folder instead of deleting it: the one way a run, evaluation or record that
must be redone is moved out of the way."""
from __future__ import annotations

from pathlib import Path


def move_aside(path: Path, label: str) -> Path | None:
    """Rename ``path`` to ``<name>.<label>-<k>`` (the first free ``k`` from 1) beside it and return
    the new path; None if ``path`` does not exist."""
    path = Path(path)
    if not path.exists():
        return None
    k = 1
    while path.with_name(f"{path.name}.{label}-{k}").exists():
        k += 1
    aside = path.with_name(f"{path.name}.{label}-{k}")
    path.rename(aside)
    return aside
