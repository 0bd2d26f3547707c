"""Pluggable text encoders: a small trainable byte-level transformer (``tiny``) and a loader for
a local T5 encoder directory (``t5``, via ``transformers``, frozen).

Interface: ``forward(list of str) -> (tokens (B, L, dim), mask (B, L) bool, True = real token)``.
"""
from __future__ import annotations

import torch
from torch import nn

from deva_bench.errors import DevaError, UsageError
from deva_bench.models.deva.config import TextConfig
from deva_bench.models.deva.text_cache import CachedTextEncoder


class TinyTextEncoder(nn.Module):
    """UTF-8 bytes → embeddings → a few transformer layers. Trainable; no vocabulary file needed."""

    trainable = True

    def __init__(self, cfg: TextConfig):
        super().__init__()
        self.max_tokens = cfg.max_tokens
        self.embed = nn.Embedding(257, cfg.dim)          # 256 bytes + padding
        self.pos = nn.Parameter(torch.zeros(cfg.max_tokens, cfg.dim))
        nn.init.normal_(self.pos, std=0.02)
        layer = nn.TransformerEncoderLayer(cfg.dim, cfg.heads, 4 * cfg.dim, dropout=0.0, batch_first=True,
                                           norm_first=True)
        self.encoder = nn.TransformerEncoder(layer, cfg.layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(cfg.dim)

    def tokenize(self, texts: list[str], device=None) -> tuple[torch.Tensor, torch.Tensor]:
        ids = torch.full((len(texts), self.max_tokens), 256, dtype=torch.long)
        for i, s in enumerate(texts):
            b = list(s.lower().encode("utf-8"))[: self.max_tokens] or [32]
            ids[i, : len(b)] = torch.tensor(b)
        return ids.to(device), (ids != 256).to(device)

    def forward(self, texts: list[str]):
        ids, mask = self.tokenize(texts, self.pos.device)
        x = self.embed(ids) + self.pos
        x = self.encoder(x, src_key_padding_mask=~mask)
        return self.norm(x), mask


class T5TextEncoder(nn.Module):
    """A frozen T5 encoder from a local Hugging Face directory (``transformers`` must be installed)."""

    trainable = False

    def __init__(self, cfg: TextConfig):
        super().__init__()
        try:
            from transformers import AutoTokenizer, T5EncoderModel
        except ImportError:
            raise DevaError("text kind 't5' needs the 'transformers' package: pip install transformers") from None
        self.max_tokens = cfg.max_tokens
        self.tok = AutoTokenizer.from_pretrained(cfg.path, local_files_only=True)
        self.model = T5EncoderModel.from_pretrained(cfg.path, local_files_only=True, use_safetensors=True).eval()
        if self.model.config.d_model != cfg.dim:
            raise UsageError(f"T5 at {cfg.path} has width {self.model.config.d_model}, config says {cfg.dim}")

    @torch.no_grad()
    def forward(self, texts: list[str]):
        enc = self.tok(texts, padding="max_length", truncation=True, max_length=self.max_tokens, return_tensors="pt")
        dev = next(self.model.parameters()).device
        out = self.model(input_ids=enc.input_ids.to(dev), attention_mask=enc.attention_mask.to(dev))
        return out.last_hidden_state, enc.attention_mask.bool().to(dev)


TEXT_ENCODERS = {"tiny": TinyTextEncoder, "t5": T5TextEncoder, "cached": CachedTextEncoder}


def build_text_encoder(cfg: TextConfig) -> nn.Module:
    if cfg.kind not in TEXT_ENCODERS:
        raise UsageError(f"unknown text encoder kind {cfg.kind!r}; valid: {', '.join(TEXT_ENCODERS)}")
    return TEXT_ENCODERS[cfg.kind](cfg)
