"""Where the LeRobot interpreter is, and how a deva-bench command is started in it.

lerobot 0.6.x needs Python >= 3.12 and torch < 2.12, so it lives in its own venv
(``.venv-lerobot``, built by ``scripts/setup_lerobot.sh``), never in the project's. The process gets
deva-bench from this checkout through ``PYTHONPATH``, as a ``--sim-python`` worker does
(deva_bench/envs/subprocess/client.py).
"""
from __future__ import annotations

import os
from pathlib import Path

from deva_bench.errors import UsageError
from deva_bench.paths import REPO_DIR

PYTHON_ENV = "DEVA_LEROBOT_PYTHON"
SETUP_SCRIPT = "scripts/setup_lerobot.sh"


def default_python() -> Path:
    """``$DEVA_LEROBOT_PYTHON``, else ``<checkout>/.venv-lerobot/bin/python``."""
    return Path(os.environ.get(PYTHON_ENV) or REPO_DIR / ".venv-lerobot" / "bin" / "python")


def lerobot_python(python: str | Path | None = None) -> str:
    """The interpreter to run lerobot with; UsageError naming the set-up script if it is missing."""
    path = Path(python).expanduser() if python else default_python()
    if not path.exists():
        raise UsageError(f"LeRobot policies run in their own Python 3.12 venv: {path} does not exist; "
                         f"build it with {SETUP_SCRIPT} (or set ${PYTHON_ENV})")
    return str(path)


def subprocess_env() -> dict[str, str]:
    """The environment of a deva-bench process in the LeRobot venv: this checkout first on PYTHONPATH,
    Hugging Face hubs offline (a policy folder or dataset is local; nothing is downloaded)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO_DIR), *filter(None, [env.get("PYTHONPATH")])])
    env.setdefault("HF_HUB_OFFLINE", "1")
    env.setdefault("HF_DATASETS_OFFLINE", "1")
    env.setdefault("WANDB_MODE", "disabled")
    return env
