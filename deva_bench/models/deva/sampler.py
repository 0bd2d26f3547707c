"""Training batches: :func:`collate` (samples → a Batch), :class:`BatchSampler` (each step's global
batch, split over processes and micro-batches) and :func:`noise_seed` (each micro-batch's noise)."""
from __future__ import annotations

import numpy as np
import torch

from deva_bench.models.deva.data import EpisodeDataset, Sample
from deva_bench.models.deva.model import Batch


def collate(samples: list[Sample], device: str = "cpu") -> Batch:
    """Stack samples into a Batch (frames → float in [-1, 1], channels first)."""
    frames = torch.from_numpy(np.stack([s.frames for s in samples])).to(device)
    frames = frames.permute(0, 1, 4, 2, 3).float() / 127.5 - 1.0
    opt = lambda name: (None if getattr(samples[0], name) is None  # noqa: E731
                        else torch.from_numpy(np.stack([getattr(s, name) for s in samples])).float().to(device))
    return Batch(frames=frames, actions=torch.from_numpy(np.stack([s.actions for s in samples])).to(device),
                 state=torch.from_numpy(np.stack([s.state for s in samples])).to(device),
                 instructions=[s.instruction for s in samples], affordance=opt("affordance"), depth=opt("depth"),
                 depth_valid=opt("depth_valid"))


class BatchSampler:
    """Step s's global batch: ``batch x accumulate x world`` samples drawn (with replacement) from
    ``indices`` of ``ds`` by one RNG seeded with ``seed`` -- the same draw on every process -- cut
    into micro-batches of ``batch``; process ``rank`` takes micro-batches ``rank*accumulate`` ..
    ``(rank+1)*accumulate - 1``. Each micro-batch's noise is seeded by (seed, phase, step, its
    index) (:func:`noise_seed`), so a step's samples, noise and averaged gradient depend on the
    global batch only: N processes with accumulation A train as one process with accumulation N*A.
    Its RNG state (the data position) is part of the resume state."""

    def __init__(self, ds: EpisodeDataset, indices: list[int], batch: int, seed: int, device: str = "cpu",
                 accumulate: int = 1, world: int = 1, rank: int = 0):
        self.ds, self.indices, self.batch, self.device = ds, list(indices), batch, device
        self.accumulate, self.world, self.rank = accumulate, world, rank
        self.rng = np.random.default_rng(seed)

    @property
    def global_batch(self) -> int:
        """Samples per optimiser step over all processes: batch x accumulate x world."""
        return self.batch * self.accumulate * self.world

    def __call__(self, step: int) -> list[tuple[int, Batch]]:
        """This process's micro-batches of ``step``: (global micro-batch index, Batch)."""
        idx = self.rng.integers(len(self.indices), size=self.global_batch)
        mine = range(self.rank * self.accumulate, (self.rank + 1) * self.accumulate)
        return [(j, collate(self.ds.samples([self.indices[int(i)] for i in idx[j * self.batch:(j + 1) * self.batch]]),
                            self.device)) for j in mine]


def noise_seed(seed: int, stage, step: int, micro: int) -> int:
    """The seed of micro-batch ``micro``'s noise at ``step`` of phase ``stage``."""
    phase = {"tokenizer": 0, 1: 1, 2: 2}.get(stage, 3)
    return int(np.random.SeedSequence([seed, phase, step, micro]).generate_state(1, np.uint64)[0] >> 1)


def dataset_batches(ds: EpisodeDataset, batch: int, seed: int, device: str = "cpu") -> BatchSampler:
    """Random batches over every sample of ``ds``."""
    return BatchSampler(ds, list(range(len(ds))), batch, seed, device)
