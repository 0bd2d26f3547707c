"""Multi-process DeVA training: the torchrun process group, FSDP full sharding, full-state gathers.

``deva-bench train deva --nproc N`` starts ``python -m torch.distributed.run --nproc_per_node N``
with the same arguments; each process calls :func:`init_from_env` (``RANK`` / ``WORLD_SIZE`` /
``LOCAL_RANK`` from torchrun; no process group when ``WORLD_SIZE`` is 1 or unset). Backend NCCL on
CUDA (one GPU per process, ``cuda:<LOCAL_RANK>``), gloo on CPU.

:func:`shard` applies FSDP2 (``torch.distributed.fsdp.fully_shard``, full shard: every trained
parameter, its gradient and its AdamW moments live as 1/N slices) to each video block and action
layer, then to the whole model; ``losses`` and ``sample_video`` are registered as forward methods,
so they all-gather what they need. Parameters frozen in the phase (tokenizer, text encoder,
stage-2 decoders) are left out of the sharding: replicated, never reduced. On CUDA the gathered
parameters are bf16 and gradients reduced in fp32 (``MixedPrecisionPolicy``; inputs are not cast,
bf16 autocast does the matmuls as in one process), on CPU everything is fp32.

Checkpoints stay in the single-process format of :mod:`deva_bench.models.deva.train_state`:
:func:`full_model_state` / :func:`full_optimizer_state` gather the full tensors to rank 0 (CPU),
keyed as a one-process model / optimizer would be, and :func:`load_optimizer_state` spreads such a
state over the shards. A run can be resumed under another process count when its global batch
(batch x accumulate x processes) is the same.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist


@dataclass(frozen=True)
class Dist:
    """Where this process stands: ``rank`` of ``world`` processes, and its torch ``device``."""
    rank: int = 0
    world: int = 1
    local_rank: int = 0
    device: str = "cpu"
    owned: bool = False     # this Dist started the process group (close() ends it)

    @property
    def main(self) -> bool:
        return self.rank == 0

    @property
    def active(self) -> bool:
        return self.world > 1

    def barrier(self) -> None:
        if self.active:
            dist.barrier()

    def mean(self, values: dict[str, float]) -> dict[str, float]:
        """The mean of each value over the processes (the same keys on every rank)."""
        if not self.active or not values:
            return dict(values)
        keys = sorted(values)
        t = torch.tensor([float(values[k]) for k in keys], dtype=torch.float64)
        if self.device.startswith("cuda"):
            t = t.to(self.device)
        dist.all_reduce(t)
        return {k: float(v) / self.world for k, v in zip(keys, t.cpu().tolist())}

    def any(self, flag: bool) -> bool:
        """True on every rank when ``flag`` is true on any."""
        if not self.active:
            return bool(flag)
        t = torch.tensor([1.0 if flag else 0.0], device=self.device if self.device.startswith("cuda") else "cpu")
        dist.all_reduce(t)
        return bool(t.item() > 0)


def init_from_env(device: str = "cpu") -> Dist:
    """The process group torchrun describes in the environment (none for a single process)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return Dist(device=device)
    rank, local = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    cuda = device.startswith("cuda")
    if cuda:
        torch.cuda.set_device(local)
        device = f"cuda:{local}"
    owned = not dist.is_initialized()
    if owned:
        dist.init_process_group("nccl" if cuda else "gloo")
    return Dist(rank=rank, world=world, local_rank=local, device=device, owned=owned)


def close(d: Dist) -> None:
    """End the process group :func:`init_from_env` started (one already running is left alone)."""
    if d.owned and dist.is_initialized():
        dist.destroy_process_group()


def shard(model, d: Dist):
    """FSDP2 full sharding of ``model`` for the phase its ``set_stage`` chose (call that first):
    one unit per video block and action layer, the rest in the root unit; frozen parameters are
    ignored (replicated). Returns the same module object, now sharded."""
    from torch.distributed.fsdp import MixedPrecisionPolicy, fully_shard, register_fsdp_forward_method

    # inputs (frames, action targets) stay fp32: bf16 autocast does the matmuls, the losses stay fp32
    mp = (MixedPrecisionPolicy(param_dtype=torch.bfloat16, reduce_dtype=torch.float32, cast_forward_inputs=False)
          if d.device.startswith("cuda") else MixedPrecisionPolicy())
    frozen = {p for p in model.parameters() if not p.requires_grad}
    units = [*(model.video.blocks if model.video is not None else []),
             *(model.action.layers if model.action is not None and hasattr(model.action, "layers") else [])]
    for unit in units:
        if any(p.requires_grad for p in unit.parameters()):
            fully_shard(unit, mp_policy=mp, ignored_params={p for p in unit.parameters() if p in frozen} or None)
    fully_shard(model, mp_policy=mp, ignored_params=frozen or None)
    for name in ("losses", "sample_video"):
        register_fsdp_forward_method(model, name)
    return model


def reshard(model) -> None:
    """Put a sharded model's parameters back to their shards (FSDP keeps the root's gathered after
    a forward without backward, e.g. an evaluation): the optimizer and the state gathers must see
    the sharded parameters. A no-op for a plain model."""
    from torch.distributed.fsdp import FSDPModule

    for m in model.modules():
        if isinstance(m, FSDPModule):
            m.reshard()


def _options(everywhere: bool = False):
    from torch.distributed.checkpoint.state_dict import StateDictOptions

    return StateDictOptions(full_state_dict=True, cpu_offload=not everywhere)


def full_model_state(model, d: Dist, everywhere: bool = False) -> dict[str, torch.Tensor]:
    """Every weight as a full CPU tensor on rank 0 (an empty dict elsewhere; ``everywhere``: on
    every rank, gathered on the device first); all ranks must call."""
    if not d.active:
        return {k: v.detach().to("cpu").contiguous() for k, v in model.state_dict().items()}
    from torch.distributed.checkpoint.state_dict import get_model_state_dict

    sd = get_model_state_dict(model, options=_options(everywhere))
    return {k: v.detach().to("cpu").contiguous() for k, v in sd.items()} if d.main or everywhere else {}


def _names(model, params) -> list[str]:
    names = {id(p): n for n, p in model.named_parameters()}
    return [names[id(p)] for p in params]


def full_optimizer_state(model, opt, params, d: Dist) -> dict:
    """The optimizer state as a one-process ``opt.state_dict()`` would hold it (integer ids in the
    order of ``params``, full CPU tensors) on rank 0; {} elsewhere. All ranks must call."""
    if not d.active:
        return opt.state_dict()
    from torch.distributed.checkpoint.state_dict import get_optimizer_state_dict

    sd = get_optimizer_state_dict(model, opt, options=_options())
    if not d.main:
        return {}
    reshard(model)
    fqns = _names(model, params)
    index = {n: i for i, n in enumerate(fqns)}
    state = {index[n]: dict(st) for n, st in sd["state"].items()}
    groups = [{**g, "params": [index[n] for n in g["params"]]} for g in sd["param_groups"]]
    return {"state": state, "param_groups": groups}


def load_optimizer_state(model, opt, params, sd: dict, d: Dist) -> None:
    """Load a one-process optimizer state (integer ids in the order of ``params``, full tensors;
    every rank passes the same) into ``opt``, over the shards when distributed."""
    if not d.active:
        opt.load_state_dict(sd)
        return
    from torch.distributed.checkpoint.state_dict import StateDictOptions, set_optimizer_state_dict

    reshard(model)
    fqns = _names(model, params)
    state = {fqns[int(i)]: st for i, st in sd["state"].items()}
    groups = [{**g, "params": [fqns[int(i)] for i in g["params"]]} for g in sd["param_groups"]]
    set_optimizer_state_dict(model, opt, {"state": state, "param_groups": groups},
                             options=StateDictOptions(full_state_dict=True))


def local_norm(value) -> float:
    """A clip_grad_norm_ result as a float (a DTensor norm is the same on every rank)."""
    from torch.distributed.tensor import DTensor

    return float(value.full_tensor() if isinstance(value, DTensor) else value)
