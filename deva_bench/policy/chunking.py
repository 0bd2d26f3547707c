"""Action chunking, implemented once: execute the first ``k`` actions of a chunk, then replan."""
from __future__ import annotations

from collections import deque
from typing import Any, Mapping, Sequence

import numpy as np

from deva_bench.errors import DevaError
from deva_bench.policy.base import EpisodeInfo, Policy


class BadAction(DevaError):
    """A policy returned an action of the wrong shape or with NaN/inf."""


def check_chunk(chunk: Any, action_dim: int) -> np.ndarray:
    """Validate one chunk: shape ``(T, action_dim)`` (a bare ``(action_dim,)`` is one step), finite."""
    a = np.asarray(chunk, dtype=np.float64)
    if a.ndim == 1:
        a = a[None]
    if a.ndim != 2 or a.shape[1] != action_dim or a.shape[0] < 1:
        raise BadAction(f"policy returned an action of shape {np.shape(chunk)}, expected (T, {action_dim})")
    if not np.all(np.isfinite(a)):
        raise BadAction("policy returned a non-finite action (NaN or inf)")
    return a


class ChunkExecutor:
    """Wraps a policy; keeps a per-slot queue of pending actions and calls the policy only for
    slots whose queue is empty, in one batch. ``execute`` = how many actions of each chunk to run
    before replanning (None: the whole chunk)."""

    def __init__(self, policy: Policy, execute: int | None = None):
        if execute is not None and (isinstance(execute, bool) or not isinstance(execute, int) or execute < 1):
            raise ValueError(f"execute must be an integer >= 1 or None (the whole chunk), got {execute!r}")
        self.policy = policy
        self.execute = execute
        self._queues: dict[int, deque[np.ndarray]] = {}

    def reset(self, slot: int, episode: EpisodeInfo) -> None:
        self._queues[slot] = deque()
        self.policy.reset(slot, episode)

    def needs_query(self, slot: int) -> bool:
        """True when ``slot``'s next action needs a policy call (its chunk is used up)."""
        return not self._queues.get(slot)

    def next_actions(self, slots: Sequence[int], observations: Sequence[Mapping[str, Any]]) -> list[np.ndarray]:
        """One action per slot; the policy is called once, for the slots that need a new chunk."""
        need = [i for i, s in enumerate(slots) if not self._queues.setdefault(s, deque())]
        if need:
            chunks = self.policy.act([slots[i] for i in need], [observations[i] for i in need])
            if len(chunks) != len(need):
                raise BadAction(f"policy returned {len(chunks)} chunks for {len(need)} observations")
            for i, chunk in zip(need, chunks):
                a = check_chunk(chunk, self.policy.spec.action_dim)
                k = len(a) if self.execute is None else min(self.execute, len(a))
                self._queues[slots[i]].extend(a[:k])
        return [self._queues[s].popleft() for s in slots]
