"""Run one episode on an env the caller made: the shared driver (runner/executors/driver.py) over a
one-slot transport around that env, so it follows exactly the rules of every run. Anything that
goes wrong inside the episode (simulator exception, bad action, policy error) is returned as an
``EpisodeResult`` with ``error`` set: an error, not a failure. The env is never closed here.
"""
from __future__ import annotations

from typing import Any

from deva_bench.protocol import SuiteProtocol
from deva_bench.runner.episode import StepRecorder, episode_info, reset_options, with_policy_extras
from deva_bench.types import EpisodeKey, EpisodeResult


def run_episode(env: Any, executor: Any, protocol: SuiteProtocol, key: EpisodeKey,
                recorder: StepRecorder | None = None) -> EpisodeResult:
    """One episode of ``key`` on an already-created env of the key's task (``executor``: a
    ``ChunkExecutor``; slot 0)."""
    from deva_bench.runner.executors.base import ExecConfig, Job, Sink
    from deva_bench.runner.executors.driver import drive
    from deva_bench.runner.executors.host import EnvHost
    from deva_bench.runner.executors.inprocess import LocalTransport

    results: list[EpisodeResult] = []
    protocols = {key.suite: protocol}
    transport = LocalTransport(host=EnvHost.around(env, protocol, key))
    drive(Job([key], protocols, {}, (), executor, recorder), Sink(results.append, lambda suite, record: None),
          transport, ExecConfig())
    return results[0]


__all__ = ["StepRecorder", "episode_info", "reset_options", "run_episode", "with_policy_extras"]
