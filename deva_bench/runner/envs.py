"""Create the env of one suite task through its registered gymnasium id (lazy entry point)."""
from __future__ import annotations

from typing import Any, Callable, Sequence

import gymnasium as gym

from deva_bench.protocol import SuiteProtocol

EnvWrapper = Callable[[gym.Env, SuiteProtocol], gym.Env]


def make_env(protocol: SuiteProtocol, task: int, env_kwargs: dict[str, Any] | None = None,
             wrappers: Sequence[str] = ()) -> gym.Env:
    """``gym.make("deva_bench/<suite>-v0", task=task, **env_kwargs)`` then each wrapper
    (a registered ``"module:callable(env, protocol) -> env"``, see runner/wrappers.py) in order."""
    from deva_bench.envs.registration import NAMESPACE, register_envs
    from deva_bench.runner.wrappers import load_wrapper

    fns = [load_wrapper(ref) for ref in wrappers]  # registered wrappers only, checked before the env is made
    register_envs()
    env = gym.make(f"{NAMESPACE}/{protocol.name}-v0", task=task, **(env_kwargs or {}))
    for fn in fns:
        env = fn(env, protocol)
    return env
