"""Pluggable video tokenizers: a small trainable conv autoencoder (``tiny``), a loader for a
frozen Cosmos-style tokenizer from a local directory (``jit``: ``encoder.jit`` + ``decoder.jit``)
and the Wan2.1 VAE of Cosmos-Predict2 from its checkpoint file (``wan2pt1``, :mod:`.wan_vae`).

Interface: ``encode(frames (B, T, 3, H, W) in [-1, 1]) -> latents (B, C, T, H/f, W/f)`` and
``decode(latents) -> frames``; ``trainable`` says whether stage 1 trains it.
"""
from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from deva_bench.errors import UsageError
from deva_bench.models.deva.config import TokenizerConfig
from deva_bench.models.deva.wan_vae import Wan21Tokenizer


class TinyVAE(nn.Module):
    """A deterministic conv autoencoder, ``spatial_factor`` = 8, frames encoded independently."""

    trainable = True

    def __init__(self, cfg: TokenizerConfig):
        super().__init__()
        h, c = cfg.hidden, cfg.latent_channels
        act = nn.SiLU
        self.enc = nn.Sequential(
            nn.Conv2d(3, h, 3, 2, 1), act(), nn.Conv2d(h, 2 * h, 3, 2, 1), act(),
            nn.Conv2d(2 * h, 2 * h, 3, 2, 1), act(), nn.Conv2d(2 * h, c, 1))
        self.dec = nn.Sequential(
            nn.Conv2d(c, 2 * h, 3, 1, 1), act(), nn.Upsample(scale_factor=2), nn.Conv2d(2 * h, 2 * h, 3, 1, 1), act(),
            nn.Upsample(scale_factor=2), nn.Conv2d(2 * h, h, 3, 1, 1), act(),
            nn.Upsample(scale_factor=2), nn.Conv2d(h, 3, 3, 1, 1))

    def encode(self, frames: torch.Tensor) -> torch.Tensor:
        b, t = frames.shape[:2]
        z = torch.tanh(self.enc(frames.flatten(0, 1)))   # bounded latents, std ~0.5 like EDM's sigma_data
        return z.unflatten(0, (b, t)).transpose(1, 2)

    def decode(self, latents: torch.Tensor) -> torch.Tensor:
        b, _, t = latents.shape[:3]
        x = self.dec(latents.transpose(1, 2).flatten(0, 1))
        return x.unflatten(0, (b, t)).clamp(-1, 1)


class JitTokenizer(nn.Module):
    """A frozen tokenizer from TorchScript files in a local directory (the Cosmos tokenizer release
    format). Frames are passed as (B, 3, T, H, W); outputs are (B, C, T', h, w)."""

    trainable = False

    def __init__(self, cfg: TokenizerConfig):
        super().__init__()
        root = Path(cfg.path)
        files = [root / "encoder.jit", root / "decoder.jit"]
        missing = [str(p) for p in files if not p.is_file()]
        if missing:
            raise UsageError(f"tokenizer kind 'jit' needs {', '.join(missing)} (a local Cosmos tokenizer "
                             "directory: --set tokenizer.path=DIR); or tokenizer.kind='tiny' to train a small one")
        self.encoder = torch.jit.load(str(files[0]), map_location="cpu").eval()
        self.decoder = torch.jit.load(str(files[1]), map_location="cpu").eval()

    @torch.no_grad()
    def encode(self, frames: torch.Tensor) -> torch.Tensor:
        out = self.encoder(frames.transpose(1, 2))
        return out[0] if isinstance(out, (tuple, list)) else out

    @torch.no_grad()
    def decode(self, latents: torch.Tensor) -> torch.Tensor:
        return self.decoder(latents).transpose(1, 2).clamp(-1, 1)


TOKENIZERS = {"tiny": TinyVAE, "jit": JitTokenizer, "wan2pt1": Wan21Tokenizer}


def build_tokenizer(cfg: TokenizerConfig) -> nn.Module:
    """The tokenizer named by ``cfg.kind``; UsageError naming the valid kinds otherwise."""
    if cfg.kind not in TOKENIZERS:
        raise UsageError(f"unknown tokenizer kind {cfg.kind!r}; valid: {', '.join(TOKENIZERS)}")
    return TOKENIZERS[cfg.kind](cfg)
