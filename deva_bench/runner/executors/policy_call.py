"""Bounded policy calls: with ``--episode-timeout`` the policy's ``reset``/``act`` run on one
dedicated thread and the runner waits for them at most until a deadline (the earliest wall limit
of the episodes in the call). Without a timeout, calls run inline on the runner's thread.

A call past its deadline raises ``PolicyTimeout`` and stays pending: the runner records the episodes
whose limit passed as errors and may ``wait`` on for the others' later limits; once none is left it
gives the stuck call ``grace`` more seconds (``settle``). A policy still stuck after that cannot
be used any more (a thread cannot be killed): the run stops with ``PolicyHung`` (one line, exit 1,
manifest 'incomplete', ``--resume`` continues). See docs/execution.md.
"""
from __future__ import annotations

import queue
import threading
import time
from typing import Any, Callable

from deva_bench.errors import DevaError


class PolicyTimeout(Exception):
    """A policy call did not return by its deadline (``waited`` seconds)."""

    def __init__(self, waited: float):
        super().__init__(f"policy call timed out after {waited:.1f} s")
        self.waited = waited


class PolicyHung(DevaError):
    """The policy never came back from a timed-out call: the run cannot go on."""

    exit_code = 1


class _Call:
    def __init__(self, fn: Callable[[], Any]):
        self.fn, self.done = fn, threading.Event()
        self.value: Any = None
        self.exc: BaseException | None = None

    def run(self) -> None:
        try:
            self.value = self.fn()
        except BaseException as e:  # noqa: BLE001 - re-raised on the runner's thread
            self.exc = e
        self.done.set()


class PolicyCalls:
    """Runs policy calls, bounded (``bounded=True``: on a daemon thread) or inline."""

    def __init__(self, bounded: bool):
        self.bounded = bounded
        self._jobs: queue.Queue = queue.Queue()
        self._thread: threading.Thread | None = None
        self._pending: _Call | None = None  # the call in progress or timed out
        self._t0 = 0.0

    def call(self, fn: Callable[[], Any], deadline: float | None = None) -> Any:
        """``fn()``'s value (or its exception); ``PolicyTimeout`` if it is not back by ``deadline``
        (``time.monotonic()`` seconds), the call then stays pending (``wait``, ``settle``). Inline
        when unbounded or without a deadline."""
        if not self.bounded or deadline is None:
            return fn()
        if self._pending is not None:
            raise RuntimeError("policy call while a timed-out one is still running")
        if self._thread is None:
            self._thread = threading.Thread(target=self._serve, name="deva-bench-policy", daemon=True)
            self._thread.start()
        self._pending, self._t0 = _Call(fn), time.monotonic()
        self._jobs.put(self._pending)
        return self.wait(deadline)

    def wait(self, deadline: float) -> Any:
        """Keep waiting for the pending call until ``deadline``: its value, or PolicyTimeout again."""
        job = self._pending
        if not job.done.wait(max(0.0, deadline - time.monotonic())):
            raise PolicyTimeout(time.monotonic() - self._t0)
        self._pending = None
        if job.exc is not None:
            raise job.exc
        return job.value

    def settle(self, grace: float) -> bool:
        """Wait up to ``grace`` seconds for a timed-out call to return; True if it did (its result
        is dropped) and the policy may be called again."""
        if self._pending is None:
            return True
        if self._pending.done.wait(grace):
            self._pending = None
            return True
        return False

    def close(self) -> None:
        if self._thread is not None:
            self._jobs.put(None)  # an idle thread ends; a stuck daemon thread dies with the process
            self._thread = None

    def _serve(self) -> None:
        while (job := self._jobs.get()) is not None:
            job.run()
