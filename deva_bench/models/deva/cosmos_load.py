"""Load a Cosmos-Predict2 Video2World checkpoint (its official key layout) into the video expert.

The official network is ``MinimalV1LVGDiT`` / ``MiniTrainDIT`` (cosmos-policy,
``cosmos_policy/_src/predict2/networks/minimal_v4_dit.py``); its state dict holds, per block,
``self_attn`` / ``cross_attn`` (``q_proj``, ``k_proj``, ``v_proj``, ``output_proj``, ``q_norm``,
``k_norm``), ``mlp.layer1`` / ``layer2`` and three ``adaln_modulation_*`` LoRA pairs; plus the
patch embedding, the timestep embedding and its RMSNorm, the final layer, the RoPE buffers and
training counters. :data:`TOP` and :data:`PER_BLOCK` map each official name to ours, one to one
and tensor for tensor (the ``cosmos_predict2`` input layout makes the shapes and orders equal).

A checkpoint is a ``.safetensors`` file or a torch ``.pt`` / ``.pth`` (read with
``weights_only=True``: tensors only, no code), its keys under ``net_ema.`` (taken first, as
cosmos-policy's ``load_ema_to_reg``), ``net.`` or no prefix. The check is strict: every missing
key, unexpected key and shape mismatch is named in one error. RoPE buffers are checked against
the config; Transformer Engine ``._extra_state`` entries are skipped as the reference does.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import torch

from deva_bench.errors import UsageError

# official name -> ours (VideoDiT), outside the blocks
TOP = {
    "x_embedder.proj.1.weight": "patch_embed.weight",
    "t_embedder.1.linear_1.weight": "t_embed.linear_1.weight",
    "t_embedder.1.linear_2.weight": "t_embed.linear_2.weight",
    "t_embedding_norm.weight": "t_embed.norm.weight",
    "final_layer.linear.weight": "final.linear.weight",
    "final_layer.adaln_modulation.1.weight": "final.down.weight",
    "final_layer.adaln_modulation.2.weight": "final.up.weight",
}

# official name -> ours inside ``blocks.{i}.``
PER_BLOCK = {
    **{f"{a}.{o}.weight": f"{a}.{m}.weight" for a in ("self_attn", "cross_attn")
       for o, m in (("q_proj", "q"), ("k_proj", "k"), ("v_proj", "v"), ("output_proj", "o"),
                    ("q_norm", "q_norm"), ("k_norm", "k_norm"))},
    "mlp.layer1.weight": "mlp.fc1.weight",
    "mlp.layer2.weight": "mlp.fc2.weight",
    **{f"adaln_modulation_{o}.{i}.weight": f"{m}.{part}.weight"
       for o, m in (("self_attn", "mod_self"), ("cross_attn", "mod_cross"), ("mlp", "mod_mlp"))
       for i, part in ((1, "down"), (2, "up"))},
}

# official non-parameter entries: RoPE buffers (checked against the config) and training counters
ROPE_BUFFERS = ("pos_embedder.seq", "pos_embedder.dim_spatial_range", "pos_embedder.dim_temporal_range")
COUNTERS = ("accum_video_sample_counter", "accum_image_sample_counter", "accum_iteration", "accum_train_in_hours")
PREFIXES = ("net_ema.", "net.")


def key_map(blocks: int) -> dict[str, str]:
    """Every official parameter name of a ``blocks``-block network -> our VideoDiT name."""
    out = dict(TOP)
    for i in range(blocks):
        out.update({f"blocks.{i}.{k}": f"blocks.{i}.{v}" for k, v in PER_BLOCK.items()})
    return out


@dataclass
class LoadReport:
    """What a load took: the prefix, the non-parameter entries kept for export, what it skipped."""

    prefix: str
    loaded: int
    extras: dict[str, torch.Tensor] = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)


def read_checkpoint(path: Path) -> dict[str, torch.Tensor]:
    """The tensors of a ``.safetensors`` or ``.pt`` / ``.pth`` file (a ``{"model": ...}`` wrapper
    unwrapped); UsageError for anything else."""
    path = Path(path)
    if not path.is_file():
        raise UsageError(f"checkpoint {path} does not exist")
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file
        return load_file(str(path))
    if path.suffix in (".pt", ".pth"):
        try:
            obj = torch.load(str(path), map_location="cpu", weights_only=True)
        except Exception as e:  # noqa: BLE001 - any unreadable file is a usage error
            raise UsageError(f"{path}: not a tensors-only torch checkpoint ({type(e).__name__}: {e})") from None
        if isinstance(obj, dict) and isinstance(obj.get("model"), dict):
            obj = obj["model"]
        if not isinstance(obj, dict) or not all(isinstance(v, torch.Tensor) for v in obj.values()):
            raise UsageError(f"{path}: expected a state dict of tensors")
        return obj
    raise UsageError(f"checkpoint {path}: expected .safetensors, .pt or .pth")


def _strip_prefix(sd: dict[str, torch.Tensor], prefix: str | None) -> tuple[str, dict, list[str]]:
    """(prefix used, entries without it, keys of another copy skipped)."""
    if prefix is None:
        prefix = next((p for p in PREFIXES if any(k.startswith(p) for k in sd)), "")
    body, skipped = {}, []
    for k, v in sd.items():
        if prefix and k.startswith(prefix):
            body[k[len(prefix):]] = v
        elif prefix and any(k.startswith(p) for p in PREFIXES):
            skipped.append(k)             # the other copy (net. next to net_ema.)
        else:
            body[k] = v                   # an unprefixed entry: checked like the others
    return prefix, body, skipped


def rope_buffers(head_dim: int, length: int) -> dict[str, torch.Tensor]:
    """The official RoPE buffers for ``head_dim`` and a position table of ``length`` entries."""
    dim_h = head_dim // 6 * 2
    dim_t = head_dim - 2 * dim_h
    return {"pos_embedder.seq": torch.arange(length, dtype=torch.float32),
            "pos_embedder.dim_spatial_range": torch.arange(0, dim_h, 2)[: dim_h // 2].float() / dim_h,
            "pos_embedder.dim_temporal_range": torch.arange(0, dim_t, 2)[: dim_t // 2].float() / dim_t}


def key_problems(missing, unexpected, bad) -> str:
    """One line naming every missing and unexpected key and every mismatch (strict loaders)."""
    parts = [f"{len(missing)} missing: {', '.join(missing)}" if missing else "",
             f"{len(unexpected)} unexpected: {', '.join(unexpected)}" if unexpected else "",
             f"{len(bad)} mismatched: {'; '.join(bad)}" if bad else ""]
    return " | ".join(p for p in parts if p)


def load_cosmos_video(video, source, prefix: str | None = None, what: str = "checkpoint") -> LoadReport:
    """Copy an official Cosmos-Predict2 Video2World state dict (a file path or a dict) into
    ``video`` (a :class:`~deva_bench.models.deva.video_dit.VideoDiT` with the ``cosmos_predict2``
    input layout). UsageError naming every missing / unexpected key and shape mismatch."""
    if not getattr(video, "cosmos", False):
        raise UsageError("loading a Cosmos-Predict2 checkpoint needs --set video.input_layout=cosmos_predict2 "
                         "(the released network's input channels)")
    if not isinstance(source, dict):
        what = str(source)
        source = read_checkpoint(Path(source))
    used, body, skipped = _strip_prefix(source, prefix)
    ours = video.state_dict()
    kmap = key_map(len(video.blocks))
    head_dim = video.cfg.dim // video.cfg.heads
    missing = [used + k for k in kmap if k not in body]
    unexpected, bad, extras = [], [], {}
    for k, v in body.items():
        if k.endswith("._extra_state"):
            skipped.append(used + k)
        elif k in kmap:
            if tuple(v.shape) != tuple(ours[kmap[k]].shape):
                bad.append(f"{used + k} {tuple(v.shape)} vs {tuple(ours[kmap[k]].shape)}")
        elif k in COUNTERS:
            extras[k] = v
        elif k in ROPE_BUFFERS:
            want = rope_buffers(head_dim, len(body["pos_embedder.seq"]) if "pos_embedder.seq" in body else 0)[k]
            if tuple(v.shape) != tuple(want.shape) or not torch.allclose(v.float(), want):
                bad.append(f"{used + k} does not match head dim {head_dim}")
            extras[k] = v
        else:
            unexpected.append(used + k)
    if missing or unexpected or bad:
        raise UsageError(f"{what} is not a Cosmos-Predict2 video DiT of this config "
                         f"({len(video.blocks)} blocks, width {video.cfg.dim}): " + key_problems(missing, unexpected, bad))
    with torch.no_grad():
        for k, name in kmap.items():
            ours[name].copy_(body[k])
    return LoadReport(prefix=used, loaded=len(kmap), extras=extras, skipped=sorted(skipped))


def export_cosmos_video(video, extras: dict[str, torch.Tensor] | None = None, prefix: str = "net.") -> dict:
    """``video``'s weights under the official names (and ``extras``, e.g. a load's RoPE buffers and
    counters): the inverse of :func:`load_cosmos_video`."""
    ours = video.state_dict()
    out = {prefix + k: ours[name].detach().clone() for k, name in key_map(len(video.blocks)).items()}
    out.update({prefix + k: v.clone() for k, v in (extras or {}).items()})
    return out
