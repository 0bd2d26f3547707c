"""One training phase's optimisation: :func:`lr_factor` (the paper's learning-rate schedule),
:func:`make_optimizer` (AdamW + that schedule over the phase's parameters) and :func:`train` (the
step loop: micro-batch accumulation, the cross-process mean, a finite-loss check, gradient
clipping, bf16 autocast on CUDA)."""
from __future__ import annotations

import contextlib
import sys
import time
from typing import Callable

import numpy as np
import torch

from deva_bench.errors import DevaError, UsageError
from deva_bench.models.deva.model import Batch, DevaModel
from deva_bench.models.deva.sampler import noise_seed


def lr_factor(step: int, warmup: int, decay_end: int, decay_to: float = 0.3, hold: float = 0.06) -> float:
    """The paper's schedule (Table "Optimization and learning-rate schedule"): linear warm-up from
    1e-6 x lr to the peak over ``warmup`` steps, linear decay to ``decay_to`` x lr at ``decay_end``,
    then ``hold`` x lr held."""
    if step < warmup:
        return 1e-6 + (1 - 1e-6) * step / warmup
    if step < decay_end:
        return 1.0 - (1.0 - decay_to) * (step - warmup) / max(decay_end - warmup, 1)
    return hold


def make_optimizer(model: DevaModel, stage, steps: int):
    """(params, AdamW, LambdaLR) for a phase of ``steps`` steps (``decay_end`` 0 = the phase's end)."""
    from deva_bench.models.deva.distributed import reshard

    tc = model.cfg.train
    reshard(model)          # a sharded model's optimizer holds the shards
    params = model.set_stage(stage)
    if not params:
        raise UsageError(f"phase {stage!r} of config {model.cfg.name!r} has nothing to train")
    opt = torch.optim.AdamW(params, lr=tc.lr, betas=tuple(tc.betas), eps=tc.eps, weight_decay=tc.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, phase_schedule(tc, steps))
    return params, opt, sched


def phase_schedule(tc, steps: int) -> Callable[[int], float]:
    """The :func:`lr_factor` of each step of a phase of ``steps`` steps under train config ``tc``
    (warm-up capped below the phase's length; ``decay_end`` 0 = the phase's end)."""
    warmup, decay_end = min(tc.warmup, max(steps - 1, 0)), tc.decay_end or steps
    return lambda s: lr_factor(s, warmup, decay_end, tc.decay_to, tc.hold)


def train(model: DevaModel, batches: Callable[[int], Batch | list[tuple[int, Batch]]], stage, steps: int,
          seed: int = 0, log: Callable[[int, dict], None] | None = None, *, start: int = 0, optimizer=None,
          on_step: Callable[[int, object, object], None] | None = None, desc: str | None = None,
          dist=None) -> list[dict]:
    """Run optimiser steps ``start`` .. ``steps - 1`` of ``stage`` (``"tokenizer"``, 1 or 2);
    ``batches(step)`` gives each step's Batch, or this process's micro-batches as (index, Batch)
    pairs (:class:`BatchSampler`): their gradients are averaged (accumulation; over the processes
    too when ``dist`` is active, FSDP's reduce), then clipped to ``train.grad_clip`` and applied.
    ``optimizer``: a (params, opt, sched) to continue (resume); ``on_step(step, opt, sched)`` runs
    after every step (checkpointing).

    Returns one dict of loss values per step run (the global batch's mean)."""
    from tqdm import tqdm

    from deva_bench.models.deva.distributed import Dist, local_norm

    d = dist or Dist()
    tc = model.cfg.train
    if optimizer is None:
        torch.manual_seed(seed)
        optimizer = make_optimizer(model, stage, steps)
    else:
        model.set_stage(stage)
    params, opt, sched = optimizer
    model.train()
    dev = next(model.parameters()).device
    autocast = (torch.autocast("cuda", dtype=torch.bfloat16) if dev.type == "cuda" and torch.cuda.is_bf16_supported()
                else contextlib.nullcontext())
    history = []
    bar = tqdm(total=steps, initial=start, desc=desc or f"stage {stage}", disable=None if d.main else True,
               leave=False, file=sys.stderr, dynamic_ncols=True)
    try:
        for step in range(start, steps):
            t0 = time.perf_counter()
            micro = batches(step)
            if isinstance(micro, Batch):
                micro = [(0, micro)]
            opt.zero_grad(set_to_none=True)
            sums: dict[str, float] = {}
            for j, batch in micro:
                g = torch.Generator(device=dev).manual_seed(noise_seed(seed, stage, step, j))
                with autocast:
                    losses = model.losses(batch, stage, generator=g)
                (losses["total"] / len(micro)).backward()
                for k, v in losses.items():
                    sums[k] = sums.get(k, 0.0) + float(v.detach()) / len(micro)
            rec = d.mean(sums)
            bad = [k for k, v in rec.items() if not np.isfinite(v)]
            if bad:
                raise DevaError(f"phase {stage} step {step}: the loss is not finite ({', '.join(bad)}); check the "
                                "episodes' targets and the learning rate")
            gnorm = torch.nn.utils.clip_grad_norm_(params, tc.grad_clip)
            lr = opt.param_groups[0]["lr"]          # the rate this step used
            opt.step()
            sched.step()
            rec.update(step=step, grad_norm=local_norm(gnorm), lr=lr, seconds=time.perf_counter() - t0)
            history.append(rec)
            bar.update(1)
            bar.set_postfix_str(f"loss {rec['total']:.4f}")
            if log is not None:
                log(step, rec)
            if on_step is not None:
                on_step(step, opt, sched)
    finally:
        bar.close()
    model.eval()
    return history
