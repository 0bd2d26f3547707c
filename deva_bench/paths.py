"""Where deva-bench finds its data folders (suites/, policies/, results/).

The data folders live top-level in the repository; a built wheel ships copies under
``deva_bench/_data/`` (see setup.py). The wheel's copy is used when it exists (an installed
package), else the repository's (a source checkout or an editable install).
"""
from __future__ import annotations

import os
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
REPO_DIR = PACKAGE_DIR.parent
PACKAGED_DATA_DIR = PACKAGE_DIR / "_data"  # only in an installed wheel


def shipped_dir(repo_path: str, packaged_name: str) -> Path:
    """A data folder shipped with deva-bench: the wheel's copy if installed, else the repository's."""
    packaged = PACKAGED_DATA_DIR / packaged_name
    return packaged if packaged.is_dir() else REPO_DIR / repo_path


def _env_dir(var: str) -> Path | None:
    """The folder named by ``$var``; a UsageError if it is set to a folder that does not exist."""
    value = os.environ.get(var)
    if not value:
        return None
    if not Path(value).is_dir():
        from deva_bench.errors import UsageError

        raise UsageError(f"{var}={value}: no such folder")
    return Path(value)


def suites_dir() -> Path:
    """Suite protocol files: ``$DEVA_SUITES_DIR`` (must exist) or the shipped ``suites/``."""
    return _env_dir("DEVA_SUITES_DIR") or shipped_dir("suites", "suites")


def policies_dir() -> Path:
    """Policy declarations: ``$DEVA_POLICIES_DIR`` (must exist) or the shipped ``policies/``."""
    return _env_dir("DEVA_POLICIES_DIR") or shipped_dir("policies", "policies")


def reference_dir() -> Path:
    """Published numbers: ``$DEVA_REFERENCE_DIR`` or the shipped ``results/reference/``."""
    return Path(os.environ.get("DEVA_REFERENCE_DIR", shipped_dir("results/reference", "reference")))


def runs_dir() -> Path:
    """Where runs are written: ``$DEVA_RUNS_DIR`` or ``results/runs`` under the current directory."""
    return Path(os.environ.get("DEVA_RUNS_DIR", Path.cwd() / "results" / "runs"))


def cache_dir() -> Path:
    """Per-user cache (generated LIBERO config, asset verification stamps)."""
    base = os.environ.get("DEVA_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "deva-bench")
    return Path(base)
