"""Where the LeRobot interpreter is, and how a deva-bench command is started in it.

lerobot 0.6.x needs Python >= 3.12 and torch < 2.12, so it lives in its own venv
(``.venv-lerobot``, built by ``scripts/setup_lerobot.sh``), never in the project's. The process gets
this deva-bench (and nothing else of this interpreter's) through ``PYTHONPATH`` and its working
folder, both :func:`deva_bench.paths.import_root`, from :func:`deva_bench.paths.child_process_options`
as a ``--sim-python`` worker does: the repository, or for an installed wheel a folder holding
only the package (never site-packages, whose numpy and torch would shadow the venv's).
"""
from __future__ import annotations

import os
from pathlib import Path

from deva_bench.errors import UsageError
from deva_bench.paths import REPO_DIR, child_process_options

PYTHON_ENV = "DEVA_LEROBOT_PYTHON"
SETUP_SCRIPT = "scripts/setup_lerobot.sh"


def default_python() -> Path:
    """``$DEVA_LEROBOT_PYTHON``, else ``<checkout>/.venv-lerobot/bin/python``."""
    return Path(os.environ.get(PYTHON_ENV) or REPO_DIR / ".venv-lerobot" / "bin" / "python")


def lerobot_python(python: str | Path | None = None) -> str:
    """The interpreter to run lerobot with; UsageError naming the set-up script if it is missing or
    cannot be run."""
    path = Path(python).expanduser() if python else default_python()
    if not path.exists():
        raise UsageError(f"LeRobot policies run in their own Python 3.12 venv: {path} does not exist; "
                         f"build it with {SETUP_SCRIPT} (or set ${PYTHON_ENV})")
    if not path.is_file() or not os.access(path, os.X_OK):
        raise UsageError(f"LeRobot policies run in their own Python 3.12 venv: {path} is not an executable file; "
                         f"build the venv with {SETUP_SCRIPT} (or set ${PYTHON_ENV} to its bin/python)")
    return str(path)


def process_options() -> dict:
    """``env`` and ``cwd`` (subprocess keywords) of a deva-bench process in the LeRobot venv:
    :func:`deva_bench.paths.child_process_options` (this deva-bench's import root on PYTHONPATH and
    as the working folder), Hugging Face hubs offline (a policy folder or dataset is local; nothing
    is downloaded)."""
    options = child_process_options()
    for var, value in (("HF_HUB_OFFLINE", "1"), ("HF_DATASETS_OFFLINE", "1"), ("WANDB_MODE", "disabled")):
        options["env"].setdefault(var, value)
    return options
