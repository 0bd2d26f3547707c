"""Where deva-bench finds its data folders (suites/, policies/, results/).

The data folders live top-level in the repository; a built wheel ships copies under
``deva_bench/_data/`` (see setup.py). The wheel's copy is used when it exists (an installed
package), else the repository's (a source checkout or an editable install).
"""
from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
REPO_DIR = PACKAGE_DIR.parent
PACKAGED_DATA_DIR = PACKAGE_DIR / "_data"  # only in an installed wheel


def is_source_checkout() -> bool:
    """True when this deva_bench runs from the repository (a checkout or an editable install);
    False for an installed wheel, whose parent folder is site-packages, not the project."""
    return not PACKAGED_DATA_DIR.is_dir() and (REPO_DIR / "pyproject.toml").is_file()


def import_root() -> Path:
    """A folder to put on another interpreter's PYTHONPATH so it imports this deva_bench and nothing
    else: the repository, or (installed wheel) a temp folder holding one link to the package, never
    site-packages (whose numpy, torch... would shadow that interpreter's own)."""
    if is_source_checkout():
        return REPO_DIR
    tag = hashlib.sha256(str(PACKAGE_DIR).encode()).hexdigest()[:12]
    root = Path(tempfile.gettempdir()) / f"deva-bench-import-{os.getuid()}-{tag}"
    root.mkdir(exist_ok=True)
    link = root / "deva_bench"
    try:
        link.symlink_to(PACKAGE_DIR, target_is_directory=True)
    except FileExistsError:
        pass
    if link.resolve() != PACKAGE_DIR:
        raise RuntimeError(f"{link} does not point to {PACKAGE_DIR}; remove {root}")
    return root


def child_process_options() -> dict:
    """``env`` and ``cwd`` (subprocess keywords) for another interpreter that runs this deva_bench
    (a ``--sim-python`` worker, the LeRobot server and writer): :func:`import_root` first on
    PYTHONPATH and as the working folder (``python -m`` puts the working folder on sys.path), the
    rest of this process's environment as it is."""
    root = str(import_root())
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([root, *filter(None, [env.get("PYTHONPATH")])])
    return {"env": env, "cwd": root}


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
