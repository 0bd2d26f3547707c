"""Two-stage DeVA training loop.

Stage 1 trains the video expert and both decoders (L_video + L_aff + L_depth, plus the tiny
tokenizer's reconstruction). Stage 2 adds the action expert and the fusion; decoder parameters
are frozen but their losses and guidance stay in the graph, so their gradients reach the video
features. AdamW, linear warmup then linear decay, gradient clipping, bf16 autocast on CUDA.
:func:`train_stage` is the whole job behind ``deva-bench train deva`` (model from a config or a
checkpoint, dataset, checks, loop, checkpoint out).
"""
from __future__ import annotations

import contextlib
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from deva_bench.errors import UsageError
from deva_bench.models.deva.data import EpisodeDataset, Sample
from deva_bench.models.deva.model import Batch, DevaModel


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


def lr_factor(step: int, warmup: int, total: int) -> float:
    """Linear warmup over ``warmup`` steps, then linear decay to 0 at ``total``."""
    if step < warmup:
        return (step + 1) / max(warmup, 1)
    return max(0.0, (total - step) / max(total - warmup, 1))


def train(model: DevaModel, batches: Callable[[int], Batch], stage: int, steps: int,
          seed: int = 0, log: Callable[[int, dict], None] | None = None) -> list[dict]:
    """Run ``steps`` optimiser steps of ``stage``; ``batches(step)`` gives each step's Batch.

    Returns one dict of loss values per step."""
    tc = model.cfg.train
    torch.manual_seed(seed)
    params = model.set_stage(stage)
    model.train()
    opt = torch.optim.AdamW(params, lr=tc.lr, betas=tc.betas, weight_decay=tc.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: lr_factor(s, tc.warmup, steps))
    dev = next(model.parameters()).device
    autocast = (torch.autocast("cuda", dtype=torch.bfloat16) if dev.type == "cuda" and torch.cuda.is_bf16_supported()
                else contextlib.nullcontext())
    history = []
    for step in range(steps):
        t0 = time.perf_counter()
        batch = batches(step)
        with autocast:
            losses = model.losses(batch, stage)
        opt.zero_grad(set_to_none=True)
        losses["total"].backward()
        gnorm = torch.nn.utils.clip_grad_norm_(params, tc.grad_clip)
        opt.step()
        sched.step()
        rec = {k: float(v.detach()) for k, v in losses.items()}
        rec.update(step=step, grad_norm=float(gnorm), lr=sched.get_last_lr()[0], seconds=time.perf_counter() - t0)
        history.append(rec)
        if log is not None:
            log(step, rec)
    model.eval()
    return history


def dataset_batches(ds: EpisodeDataset, batch: int, seed: int, device: str = "cpu") -> Callable[[int], Batch]:
    """Random batches (with replacement) from ``ds``, reproducible from ``seed``."""
    rng = np.random.default_rng(seed)

    def get(step: int) -> Batch:
        idx = rng.integers(len(ds), size=batch)
        return collate([ds.sample(int(i)) for i in idx], device)
    return get


def _model_for(stage: int, config: str | None, init: str | None, overrides, seed: int, device: str):
    """(model, checkpoint meta): from ``init`` (its config) or a fresh ``config`` (default tiny)."""
    from deva_bench.models.deva.checkpoint import load_checkpoint
    from deva_bench.models.deva.config import get_config, override

    if init:
        if overrides:
            raise UsageError("--set cannot change the config of an --init checkpoint")
        model, _, meta = load_checkpoint(init, device=device)
        if config and config != model.cfg.name:
            raise UsageError(f"--config {config!r} but --init {init} holds config {model.cfg.name!r}")
        return model, meta
    torch.manual_seed(seed)
    model = DevaModel(override(get_config(config or "tiny"), overrides)).to(device)
    if stage == 2:
        print("deva-bench: warning: stage 2 without --init: video expert and (frozen) decoders start untrained",
              file=sys.stderr)
    return model, {}


def _dataset_for(cfg, data: Path) -> EpisodeDataset:
    """The config's view of the npz episodes in ``data``, with its action/state dims checked."""
    ds = EpisodeDataset(Path(data), tuple(cfg.cameras), cfg.layout, tuple(cfg.image_size),
                        cfg.video.future_frames, cfg.frame_stride, cfg.action.chunk)
    for what, norm, want in (("actions", ds.action_norm, cfg.action.action_dim),
                             ("states", ds.state_norm, cfg.action.state_dim)):
        if len(norm.low) != want:
            raise UsageError(f"episodes have {len(norm.low)}-dim {what}, config {cfg.name!r} wants {want}")
    return ds


def train_stage(stage: int, data: str | Path, *, config: str | None = None, init: str | None = None,
                out: str | Path | None = None, overrides=None, steps: int | None = None,
                batch: int | None = None, seed: int = 0, device: str = "cpu", log_every: int = 10) -> Path:
    """Train ``stage`` (1 or 2) on the npz episodes in ``data``; write and return the checkpoint dir.

    Default ``out``: ``checkpoints/deva_<config>_stage<N>``. Progress lines go to stdout."""
    if not Path(data).is_dir():
        raise UsageError(f"--data {data}: not a directory of episode .npz files")
    model, meta = _model_for(stage, config, init, overrides, seed, device)
    cfg = model.cfg
    if steps is not None or batch is not None:
        tc = dataclasses.replace(cfg.train, steps=steps or cfg.train.steps, batch=batch or cfg.train.batch)
        cfg = model.cfg = dataclasses.replace(cfg, train=tc)
    ds = _dataset_for(cfg, Path(data))
    print(f"deva train stage {stage}: config {cfg.name}, {len(ds.episodes)} episodes, {len(ds)} samples, "
          f"affordance={'yes' if ds.has_affordance else 'no'}, depth={'yes' if ds.has_depth else 'no'}, "
          f"{cfg.train.steps} steps x batch {cfg.train.batch}")

    def log(step, rec):
        if step % log_every == 0 or step == cfg.train.steps - 1:
            terms = " ".join(f"{k}={rec[k]:.4f}" for k in ("total", "video", "affordance", "depth", "action", "recon")
                             if k in rec)
            print(f"step {step:5d} {terms} lr={rec['lr']:.2e} ({rec['seconds']:.2f}s)", flush=True)

    hist = train(model, dataset_batches(ds, cfg.train.batch, seed, device), stage, cfg.train.steps, seed=seed, log=log)
    from deva_bench.models.deva.checkpoint import save_checkpoint

    out = Path(out or f"checkpoints/deva_{cfg.name}_stage{stage}")
    meta = {**meta, f"stage{stage}": {"steps": cfg.train.steps, "batch": cfg.train.batch, "seed": seed,
                                      "data": str(data), "first_loss": hist[0]["total"],
                                      "last_loss": hist[-1]["total"]},
            "stages_done": sorted(set(meta.get("stages_done", [])) | {stage})}
    save_checkpoint(out, model, ds.stats(), meta)
    print(f"wrote {out} ({json.dumps(meta[f'stage{stage}'])})")
    return out
