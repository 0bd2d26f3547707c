"""``EnvHost``: the env side of every backend. It lives in a worker process, a Ray actor, or (for
in-process runs) the runner itself; it creates its env lazily there (so GL contexts are made where
the env runs), keeps it for the episodes of the same task, and answers commands with plain tuples:

    ("reset", key_dict)            -> ("reset", obs, info, env_record | None)   env_record: protocol_record()
                                                                               of a newly made env
    ("step", action, observe)      -> ("step", obs, reward, terminated, truncated, info)
    ("error", message)    the episode cannot go on; the env is dropped (a fresh one next episode)
    ("fatal", message)    bad input (UsageError) that will fail every episode: the run stops

``observe`` (bool) says whether anyone (policy, recorder) will read the observation this step
returns. An unread observation is not sent back (``obs`` is None in the reply), and an env that can
skip rendering it is told by setting ``render_next`` on the unwrapped env, if it has that
attribute (lazy rendering, issue 14; see deva_bench/envs/base.py). A wrapper with
``reads_every_observation = True`` makes every observation read (a wrapper that needs every frame;
the noise perturbation does not: it draws an unrendered frame's noise anyway, perturb/axes/noise.py).
"""
from __future__ import annotations

from typing import Any

from deva_bench.protocol import SuiteProtocol
from deva_bench.types import EpisodeKey


def reads_every_observation(env) -> bool:
    """True if ``env`` or any wrapper around it declares ``reads_every_observation = True``."""
    inner = getattr(env, "unwrapped", env)
    while True:
        if getattr(type(env), "reads_every_observation", False) is True:
            return True
        if env is inner or getattr(env, "env", None) is None:
            return False
        env = env.env


class EnvHost:
    def __init__(self, protocols: dict[str, SuiteProtocol], env_kwargs: dict[str, dict[str, Any]],
                 wrappers: tuple[str, ...]):
        self.protocols = protocols
        self.env_kwargs = env_kwargs
        self.wrappers = tuple(wrappers)
        self.env = None
        self.task: tuple[str, int] | None = None
        self.owns_env = True

    @classmethod
    def around(cls, env, protocol: SuiteProtocol, key: EpisodeKey) -> "EnvHost":
        """A host for an env of ``key``'s task made by the caller (``run_episode``): never closed here."""
        host = cls({key.suite: protocol}, {}, ())
        host.env, host.task, host.owns_env = env, (key.suite, key.task), False
        return host

    def reset(self, key_dict: dict) -> tuple:
        from deva_bench.errors import UsageError
        from deva_bench.runner.episode import reset_options, short_error
        from deva_bench.runner.executors.inprocess import env_record

        key = EpisodeKey.from_dict(key_dict)
        proto = self.protocols[key.suite]
        record = None
        if self.env is None or self.task != (key.suite, key.task):
            self.drop()
            try:
                from deva_bench.runner.envs import make_env

                self.env = make_env(proto, key.task, self.env_kwargs.get(key.suite, {}), self.wrappers)
                self.task, self.owns_env = (key.suite, key.task), True
                record = env_record(self.env)
            except UsageError as e:
                return ("fatal", str(e))
            except Exception as e:  # noqa: BLE001 - recorded as this episode's error
                self.drop()
                return ("error", f"env creation failed: {short_error(e)}")
        try:
            obs, info = self.env.reset(seed=key.seed, options=reset_options(proto, key))
        except Exception as e:  # noqa: BLE001
            self.drop()
            return ("error", short_error(e))
        return ("reset", obs, info, record)

    def step(self, action, observe: bool = True) -> tuple:
        from deva_bench.runner.episode import short_error

        if self.env is None:
            return ("error", "step without an env (worker lost its env)")
        observe = bool(observe) or reads_every_observation(self.env)
        try:
            inner = self.env.unwrapped
            if hasattr(inner, "render_next"):  # SuiteEnv (and --sim-python clients): see envs/base.py
                inner.render_next = observe
            obs, reward, terminated, truncated, info = self.env.step(action)
        except Exception as e:  # noqa: BLE001
            self.drop()
            return ("error", short_error(e))
        return ("step", obs if observe else None, float(reward), bool(terminated), bool(truncated), info)

    def drop(self) -> None:
        from deva_bench.runner.executors.inprocess import close_env

        if self.owns_env:
            close_env(self.env)
        self.env, self.task = None, None

    def handle(self, msg: tuple) -> tuple | None:
        """Dispatch one command; None for ``("close",)``."""
        if msg[0] == "reset":
            return self.reset(msg[1])
        if msg[0] == "step":
            return self.step(*msg[1:])
        if msg[0] == "ping":
            return ("pong",)
        return None
