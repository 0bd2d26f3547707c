"""Held-out losses of a training phase: :func:`heldout` (fixed samples, fixed noise; with a video
expert, its sampled prediction against copying the current frame) and :func:`describe_heldout`
(the line printed for them)."""
from __future__ import annotations

import numpy as np
import torch

from deva_bench.models.deva.data import EpisodeDataset
from deva_bench.models.deva.model import DevaModel
from deva_bench.models.deva.sampler import collate
from deva_bench.models.deva.train_history import LOG_TERMS


@torch.no_grad()
def heldout(model: DevaModel, ds: EpisodeDataset, indices: list[int], stage, n: int = 8, device: str = "cpu") -> dict:
    """Losses on ``n`` held-out samples with fixed noise; with a video expert also the MSE of its
    sampled future latents and of copying the current frame's latent (the baseline to beat)."""
    from deva_bench.models.deva.distributed import reshard

    if not indices:
        return {}
    pick = [indices[int(i)] for i in np.linspace(0, len(indices) - 1, min(n, len(indices))).round()]
    batch = collate([ds.sample(i) for i in pick], device)
    model.eval()
    g = torch.Generator(device=device).manual_seed(0)
    res = {f"{k}": float(v) for k, v in model.losses(batch, stage, generator=g).items()}
    if stage != "tokenizer" and model.video is not None:
        latents = model.tokenizer.encode(batch.frames)
        cond, target = latents[:, :, :1], latents[:, :, 1:]
        pred = model.sample_video(batch.frames[:, 0], batch.instructions, generator=g)
        res["video_mse"] = float(((pred - target) ** 2).mean())
        res["copy_mse"] = float(((cond.expand_as(target) - target) ** 2).mean())
    reshard(model)
    return {k: round(v, 6) for k, v in res.items()}


def describe_heldout(res: dict, n_episodes: int) -> str:
    """One line for :func:`heldout`'s result on ``n_episodes`` held-out episodes."""
    if not res:
        return "held-out: none (a single episode; record more to measure generalisation)"
    terms = " ".join(f"{k}={res[k]:.4f}" for k in (*LOG_TERMS[1:], "video_mse") if k in res)
    line = f"held-out ({n_episodes} episode(s)): {terms}"
    if "copy_mse" in res:
        verdict = "better" if res["video_mse"] < res["copy_mse"] else "NOT better"
        line += f" | copy-the-current-frame video_mse={res['copy_mse']:.4f} (video expert {verdict})"
    return line
