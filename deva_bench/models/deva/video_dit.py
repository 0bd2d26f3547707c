"""The video expert: a latent video DiT with EDM preconditioning (Cosmos-Predict2 layout).

The first latent frame is the clean current observation (flagged by a condition-mask channel);
the following ``future_frames`` latent frames are denoised. Every block's output is returned so
the action expert and the DPT decoders can read intermediate features.
"""
from __future__ import annotations

import torch
from torch import nn

from deva_bench.models.deva.config import DevaConfig
from deva_bench.models.deva.layers import DiTBlock, FinalLayer, TimestepEmbedding, rope_3d


class VideoDiT(nn.Module):
    def __init__(self, cfg: DevaConfig):
        super().__init__()
        v, c = cfg.video, cfg.tokenizer.latent_channels
        self.cfg, self.p, self.c = v, v.patch, c
        self.patch_embed = nn.Linear((c + 1) * v.patch ** 2, v.dim, bias=False)
        self.t_embed = TimestepEmbedding(v.dim)
        self.blocks = nn.ModuleList(DiTBlock(v.dim, v.heads, v.mlp_ratio, v.adaln_lora, True, cfg.text.dim)
                                    for _ in range(v.blocks))
        self.final = FinalLayer(v.dim, c * v.patch ** 2, v.adaln_lora)

    # -- EDM preconditioning --------------------------------------------------------------------
    def precond(self, sigma: torch.Tensor):
        sd = self.cfg.sigma_data
        s = sigma.float()[:, None, None, None, None]
        c_skip = sd ** 2 / (s ** 2 + sd ** 2)
        c_out = s * sd / (s ** 2 + sd ** 2).sqrt()
        c_in = 1 / (s ** 2 + sd ** 2).sqrt()
        return c_skip, c_out, c_in, sigma.float().log() / 4

    def forward(self, noisy: torch.Tensor, cond: torch.Tensor, sigma: torch.Tensor, text, text_mask,
                extra_tokens: torch.Tensor | None = None):
        """``noisy`` (B, C, F, h, w) future latents at noise ``sigma`` (B,); ``cond`` (B, C, 1, h, w).
        ``extra_tokens`` (B, M, D) (the ``unified`` variant's action tokens) join the sequence of every
        block (no rotary position: angle 0).

        Returns (denoised future latents (B, C, F, h, w), [block features (B, N, D)] of the video
        tokens, token grid (T, h', w'), the last block's output for ``extra_tokens`` or None).
        """
        c_skip, c_out, c_in, c_noise = self.precond(sigma)
        x = torch.cat([cond, (c_in * noisy).to(cond.dtype)], dim=2)
        mask = torch.zeros_like(x[:, :1])
        mask[:, :, 0] = 1.0
        tokens, grid = self.patchify(torch.cat([x, mask], dim=1))
        h = self.patch_embed(tokens)
        emb, lora = self.t_embed(c_noise * 250.0)
        rope = rope_3d(*grid, self.cfg.dim // self.cfg.heads, device=h.device)
        n = h.shape[1]
        if extra_tokens is not None:
            h = torch.cat([h, extra_tokens.to(h.dtype)], dim=1)
            rope = torch.cat([rope, rope.new_zeros(extra_tokens.shape[1], rope.shape[1])])
        feats = []
        for blk in self.blocks:
            h = blk(h, emb, lora, context=text, key_mask=text_mask, rope=rope)
            feats.append(h[:, :n])
        out = self.unpatchify(self.final(h[:, :n], emb, lora), grid)[:, :, 1:]
        denoised = c_skip * noisy.float() + c_out * out.float()
        return denoised, feats, grid, (h[:, n:] if extra_tokens is not None else None)

    def patchify(self, x: torch.Tensor):
        b, c, t, hh, ww = x.shape
        p = self.p
        x = x.view(b, c, t, hh // p, p, ww // p, p).permute(0, 2, 3, 5, 1, 4, 6)
        return x.reshape(b, t * (hh // p) * (ww // p), c * p * p), (t, hh // p, ww // p)

    def unpatchify(self, tokens: torch.Tensor, grid) -> torch.Tensor:
        t, gh, gw = grid
        p, b = self.p, tokens.shape[0]
        x = tokens.view(b, t, gh, gw, self.c, p, p).permute(0, 4, 1, 2, 5, 3, 6)
        return x.reshape(b, self.c, t, gh * p, gw * p)
