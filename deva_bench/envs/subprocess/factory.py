"""Create a suite's env in this process, or in a worker under another interpreter.

The interpreter is, first found: the ``sim_python`` keyword, ``$DEVA_SIM_PYTHON_<SUITE>`` (suite name
upper-cased), ``$DEVA_SIM_PYTHON``, the suite file's ``python:`` key (``~`` and ``$VARS`` expanded). None
of them set: the env class from ``env_entry_point`` (a SuiteEnv subclass, checked by
:func:`deva_bench.envs.base.suite_env_class`) is created here.
"""
from __future__ import annotations

import os
from typing import Any

from deva_bench.protocol import SuiteProtocol, load_suite


def sim_python_for(protocol: SuiteProtocol, explicit: str | None = None) -> str | None:
    """Which interpreter runs ``protocol``'s env (None: this process)."""
    for value in (explicit, os.environ.get(f"DEVA_SIM_PYTHON_{protocol.name.upper()}"),
                  os.environ.get("DEVA_SIM_PYTHON"), protocol.options.get("python")):
        if value:
            return os.path.expanduser(os.path.expandvars(str(value)))
    return None


def make_suite_env(suite: str, task: int = 0, sim_python: str | None = None, **kwargs: Any):
    """The gymnasium entry point of every deva-bench suite id."""
    proto = load_suite(suite)
    python = sim_python_for(proto, sim_python)
    if python is None:
        from deva_bench.envs.base import suite_env_class

        return suite_env_class(proto)(suite=proto.name, task=task, **kwargs)
    from deva_bench.envs.subprocess.client import SubprocessEnv

    return SubprocessEnv(proto.name, task, python=python, env_kwargs=kwargs)
