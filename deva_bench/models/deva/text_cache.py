"""Instruction embeddings computed once and cached as safetensors (the frozen T5-XXL encoder of
the paper is too large to run at every training step; cosmos-policy ships them as a pickle,
``t5_embeddings.pkl``, which is never read here).

A cache is a directory with one file per instruction, ``<sha256 of the UTF-8 text>.safetensors``
holding ``embedding`` (n, D) (the real tokens only) and, as metadata, the text, the encoder's
name and width. :func:`precompute` fills it with any encoder that follows the text-encoder
interface (``texts -> (tokens (B, L, D), mask (B, L))``); :class:`CachedTextEncoder` (text kind
``cached``, ``text.path`` = the directory) returns the cached embeddings padded to
``text.max_tokens`` with their mask, and names the instruction (and the fix) when one is missing.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path

import torch
from torch import nn

from deva_bench.errors import UsageError
from deva_bench.models.deva.config import TextConfig


def text_key(text: str) -> str:
    """The cache file stem of an instruction: sha256 of its UTF-8 bytes (hex)."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


@torch.no_grad()
def precompute(texts, encoder, directory: Path, encoder_name: str) -> list[str]:
    """Embed every instruction of ``texts`` not yet in ``directory`` with ``encoder`` and write it
    (atomically: temp file, then rename). Returns the instructions it computed."""
    from safetensors.torch import save_file

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    todo = [t for t in dict.fromkeys(texts) if not (directory / f"{text_key(t)}.safetensors").is_file()]
    for text in todo:
        tokens, mask = encoder([text])
        emb = tokens[0][mask[0].bool()].detach().to("cpu").contiguous()
        path = directory / f"{text_key(text)}.safetensors"
        tmp = path.with_suffix(".tmp")
        save_file({"embedding": emb}, str(tmp), metadata={"text": text, "encoder": encoder_name,
                                                        "dim": str(emb.shape[-1])})
        os.replace(tmp, path)
    return todo


def read_cached(directory: Path, text: str) -> tuple[torch.Tensor, dict]:
    """(embedding (n, D), metadata) of ``text``; UsageError if it is not cached or the file
    belongs to another text."""
    from safetensors import safe_open

    path = Path(directory) / f"{text_key(text)}.safetensors"
    if not path.is_file():
        raise UsageError(f"instruction {text!r} has no cached embedding in {directory}; compute the cache first "
                         "(deva_bench.models.deva.text_cache.precompute with the T5 encoder)")
    with safe_open(str(path), framework="pt") as f:
        meta = f.metadata() or {}
        emb = f.get_tensor("embedding")
    if meta.get("text") != text:
        raise UsageError(f"{path}: holds the embedding of {meta.get('text')!r}, not {text!r}")
    return emb, meta


class CachedTextEncoder(nn.Module):
    """Text kind ``cached``: embeddings read from the cache directory ``cfg.path`` (frozen)."""

    trainable = False

    def __init__(self, cfg: TextConfig):
        super().__init__()
        if not cfg.path or not Path(cfg.path).is_dir():
            raise UsageError(f"text kind 'cached' needs the embedding cache directory: --set text.path=DIR "
                             f"(got {cfg.path!r})")
        self.dir, self.dim, self.max_tokens = Path(cfg.path), cfg.dim, cfg.max_tokens
        self.register_buffer("anchor", torch.zeros(0), persistent=False)     # follows .to(device)

    def forward(self, texts: list[str]):
        out = torch.zeros(len(texts), self.max_tokens, self.dim)
        mask = torch.zeros(len(texts), self.max_tokens, dtype=torch.bool)
        for i, text in enumerate(texts):
            emb, _ = read_cached(self.dir, text)
            if emb.shape[-1] != self.dim:
                raise UsageError(f"cached embedding of {text!r} has width {emb.shape[-1]}, "
                                 f"config text.dim is {self.dim}")
            n = min(len(emb), self.max_tokens)
            out[i, :n], mask[i, :n] = emb[:n].float(), True
        return out.to(self.anchor.device), mask.to(self.anchor.device)
