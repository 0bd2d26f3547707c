"""DeVA training: the CPU recipe behind ``deva-bench train deva`` (:func:`train_stage`).

Phases: the tiny tokenizer first (its reconstruction loss, ``tokenizer.steps`` steps; then frozen,
so stage 1 sees fixed latents), stage 1 (video expert + decoders: L_video + L_aff + L_depth),
stage 2 (+ action expert and fusion; decoders frozen but their losses and guidance stay in the
graph, so their gradients reach the video features). AdamW with the paper's piecewise schedule
(:func:`lr_factor`), gradient clipping, bf16 autocast on CUDA.

Every ``train.save_every`` steps the output directory gets a resumable checkpoint: the weights
and AdamW moments + torch RNG state (``resume-<phase>-<step>.*.safetensors``) and
``train_state.json`` naming them (step, scheduler, param groups, the batch sampler's RNG; written
last, so a kill at any moment leaves a consistent state); ``--resume`` continues a killed run on
the same loss curve. ``history.jsonl`` holds every step's losses, ``losses.png`` plots them; at the end
of each phase the held-out episodes' losses are reported (and, as the reference, the same losses
before the phase trained: untrained decoders), with the video expert's sampled prediction next to
copying the current frame.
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

from deva_bench.errors import DevaError, UsageError
from deva_bench.models.deva.checkpoint import CONFIG, read_config, write_json
from deva_bench.models.deva.data import EpisodeDataset, Sample, dataset_spec
from deva_bench.models.deva.model import Batch, DevaModel

STATE, HISTORY, PLOT = "train_state.json", "history.jsonl", "losses.png"
LOG_TERMS = ("total", "recon", "video", "affordance", "depth", "action")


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


def lr_factor(step: int, warmup: int, decay_end: int, decay_to: float = 0.3, hold: float = 0.06) -> float:
    """The paper's schedule (Table "Optimization and learning-rate schedule"): linear warm-up from
    1e-6 x lr to the peak over ``warmup`` steps, linear decay to ``decay_to`` x lr at ``decay_end``,
    then ``hold`` x lr held."""
    if step < warmup:
        return 1e-6 + (1 - 1e-6) * step / warmup
    if step < decay_end:
        return 1.0 - (1.0 - decay_to) * (step - warmup) / max(decay_end - warmup, 1)
    return hold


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
        return self.batch * self.accumulate * self.world

    def __call__(self, step: int) -> list[tuple[int, Batch]]:
        """This process's micro-batches of ``step``: (global micro-batch index, Batch)."""
        idx = self.rng.integers(len(self.indices), size=self.global_batch)
        mine = range(self.rank * self.accumulate, (self.rank + 1) * self.accumulate)
        return [(j, collate([self.ds.sample(self.indices[int(i)]) for i in idx[j * self.batch:(j + 1) * self.batch]],
                            self.device)) for j in mine]


def noise_seed(seed: int, stage, step: int, micro: int) -> int:
    """The seed of micro-batch ``micro``'s noise at ``step`` of phase ``stage``."""
    phase = {"tokenizer": 0, 1: 1, 2: 2}.get(stage, 3)
    return int(np.random.SeedSequence([seed, phase, step, micro]).generate_state(1, np.uint64)[0] >> 1)


def dataset_batches(ds: EpisodeDataset, batch: int, seed: int, device: str = "cpu") -> BatchSampler:
    """Random batches over every sample of ``ds``."""
    return BatchSampler(ds, list(range(len(ds))), batch, seed, device)


def make_optimizer(model: DevaModel, stage, steps: int):
    """(params, AdamW, LambdaLR) for a phase of ``steps`` steps (``decay_end`` 0 = the phase's end)."""
    from deva_bench.models.deva.distributed import reshard

    tc = model.cfg.train
    reshard(model)          # a sharded model's optimizer holds the shards
    params = model.set_stage(stage)
    if not params:
        raise UsageError(f"phase {stage!r} of config {model.cfg.name!r} has nothing to train")
    opt = torch.optim.AdamW(params, lr=tc.lr, betas=tuple(tc.betas), eps=tc.eps, weight_decay=tc.weight_decay)
    decay_end = tc.decay_end or steps
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: lr_factor(s, min(tc.warmup, max(steps - 1, 0)), decay_end, tc.decay_to, tc.hold))
    return params, opt, sched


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


# -- resume state ------------------------------------------------------------------------------------
def save_train_state(out: Path, phase, step: int, model: DevaModel, opt, sched, sampler: BatchSampler,
                     meta: dict, stats: dict, *, weights: dict | None = None, optim_state: dict | None = None) -> None:
    """The resume state of ``step``: ``resume-<phase>-<step>.weights/.optimizer.safetensors`` (weights;
    AdamW moments and the torch RNG), then ``train_state.json`` naming them (step, scheduler, param
    groups, the data position -- the batch sampler's RNG and its global batch: batch, accumulate,
    processes --, meta, stats): the JSON is the commit point, so a kill at any moment leaves the
    previous consistent state. No pickle. ``weights`` / ``optim_state``: full states gathered from
    a sharded model (:mod:`~deva_bench.models.deva.distributed`), in the one-process layout."""
    from safetensors.torch import save_file

    sd = optim_state if optim_state is not None else opt.state_dict()
    tensors, scalars = {"rng.torch": torch.get_rng_state()}, {}
    for pid, st in sd["state"].items():
        for k, v in st.items():
            if torch.is_tensor(v):
                tensors[f"state.{pid}.{k}"] = v.detach().to("cpu").contiguous()
            else:
                scalars[f"{pid}.{k}"] = v
    tag = f"resume-{phase}-{step}"
    files = {"weights": f"{tag}.weights.safetensors", "optimizer": f"{tag}.optimizer.safetensors"}
    if weights is None:
        weights = {k: v.detach().to("cpu").contiguous() for k, v in model.state_dict().items()}
    for name, data in (("weights", weights), ("optimizer", tensors)):
        tmp = out / (files[name] + ".tmp")
        save_file(data, str(tmp), metadata={"step": str(step)})
        tmp.replace(out / files[name])
    write_json(out / STATE, {"phase": phase, "step": step, "files": files, "param_groups": sd["param_groups"],
                             "scalars": scalars, "scheduler": sched.state_dict(),
                             "numpy_rng": sampler.rng.bit_generator.state,
                             "batch": {"batch": sampler.batch, "accumulate": sampler.accumulate,
                                       "processes": sampler.world, "global": sampler.global_batch},
                             "meta": meta, "stats": stats})
    for f in out.glob("resume-*.safetensors"):
        if f.name not in files.values():
            f.unlink(missing_ok=True)


def read_train_state(out: Path) -> dict:
    try:
        return json.loads((out / STATE).read_text())
    except (OSError, ValueError) as e:
        raise UsageError(f"--resume {out}: unreadable {STATE} ({e})") from None


def saved_global_batch(doc: dict, batch: int) -> dict:
    """The resume state's global batch (batch, accumulate, processes, global); a state written
    before accumulation existed: ``batch`` (the config's), accumulate 1, one process."""
    return doc.get("batch") or {"batch": batch, "accumulate": 1, "processes": 1, "global": batch}


def load_train_state(out: Path, opt, sched, sampler: BatchSampler, *, model=None, params=None, dist=None) -> int:
    """Restore the optimizer, scheduler and RNG states of :func:`save_train_state`; returns the next
    step. With an active ``dist`` the one-process optimizer state is spread over the shards of
    ``model`` (``params``: the optimizer's parameters, in order)."""
    from safetensors.torch import load_file

    from deva_bench.models.deva.distributed import Dist, load_optimizer_state

    doc = read_train_state(out)
    try:
        tensors = load_file(str(out / doc["files"]["optimizer"]))
    except (OSError, ValueError) as e:
        raise UsageError(f"--resume {out}: unreadable optimizer state ({e})") from None
    state: dict[int, dict] = {}
    for name, v in tensors.items():
        if name.startswith("state."):
            _, pid, key = name.split(".", 2)
            state.setdefault(int(pid), {})[key] = v
    for name, v in doc["scalars"].items():
        pid, key = name.split(".", 1)
        state.setdefault(int(pid), {})[key] = v
    try:
        load_optimizer_state(model, opt, params, {"state": state, "param_groups": doc["param_groups"]},
                             dist or Dist())
    except (ValueError, KeyError, IndexError) as e:
        raise UsageError(f"--resume {out}: optimizer state does not fit the model ({e})") from None
    sched.load_state_dict(doc["scheduler"])
    torch.set_rng_state(tensors["rng.torch"])
    sampler.rng.bit_generator.state = doc["numpy_rng"]
    return int(doc["step"]) + 1


def read_history(out: Path) -> list[dict]:
    path = out / HISTORY
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.is_file() else []


def write_history(out: Path, history: list[dict]) -> None:
    tmp = out / (HISTORY + ".tmp")
    tmp.write_text("".join(json.dumps(r) + "\n" for r in history))
    tmp.replace(out / HISTORY)


def plot_history(history: list[dict], path: Path) -> Path | None:
    """Loss curves (one panel per phase, log scale, raw and smoothed) as a PNG; None without matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    phases = list(dict.fromkeys(str(r.get("phase", "")) for r in history))
    if not phases:
        return None
    fig, axes = plt.subplots(1, len(phases), figsize=(5 * len(phases), 3.6), squeeze=False)
    for ax, phase in zip(axes[0], phases):
        rows = [r for r in history if str(r.get("phase", "")) == phase]
        steps = np.array([r["step"] for r in rows])
        for key in LOG_TERMS:
            if key not in rows[0]:
                continue
            y = np.array([r.get(key, np.nan) for r in rows], dtype=float)
            k = max(1, len(y) // 20)
            smooth = np.convolve(y, np.ones(k) / k, mode="valid")
            line, = ax.plot(steps[k - 1:], smooth, label=key)
            ax.plot(steps, y, color=line.get_color(), alpha=0.2, linewidth=0.8)
        ax.set_yscale("log")
        ax.set_xlabel("step")
        ax.set_title(f"phase {phase}")
        ax.legend(fontsize=7)
    fig.tight_layout()
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    tmp.replace(path)
    return path


# -- held-out evaluation -------------------------------------------------------------------------------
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


def _describe_heldout(res: dict, n_episodes: int) -> str:
    if not res:
        return "held-out: none (a single episode; record more to measure generalisation)"
    terms = " ".join(f"{k}={res[k]:.4f}" for k in (*LOG_TERMS[1:], "video_mse") if k in res)
    line = f"held-out ({n_episodes} episode(s)): {terms}"
    if "copy_mse" in res:
        verdict = "better" if res["video_mse"] < res["copy_mse"] else "NOT better"
        line += f" | copy-the-current-frame video_mse={res['copy_mse']:.4f} (video expert {verdict})"
    return line


DATASET_KEYS = ("action.action_dim", "action.state_dim", "cameras", "layout", "image_size")


def fit_to_dataset(cfg, spec: dict, overrides) -> list[str]:
    """``--set`` pairs that give a fresh config the dataset's cameras and dims, and a tiling layout
    for that many views (``dataset.json``'s, else the config's when it fits, else the first that
    does; keeping the per-view size), placed before the user's own pairs. Setting cameras or dims
    by hand to something else is a UsageError; ``--set layout=`` may pick another layout for the
    same number of views."""
    import yaml

    from deva_bench.models.deva.tiling import LAYOUTS, layout_for, tile_shape

    user = {}
    for pair in overrides or []:
        key, _, value = pair.partition("=")
        user[key.strip()] = yaml.safe_load(value)
    n = len(spec["cameras"])
    derived = {"action.action_dim": spec["action_dim"], "action.state_dim": spec["state_dim"],
               "cameras": list(spec["cameras"])}
    for key, want in derived.items():
        if key in user and user[key] != want:
            raise UsageError(f"--set {key}: comes from the dataset ({want}); drop the --set")
    layout = user.get("layout") or layout_for(n, spec.get("layout") or cfg.layout)
    if layout not in LAYOUTS or LAYOUTS[layout][2] != n:
        raise UsageError(f"--set layout={layout}: the dataset has {n} camera(s) {list(spec['cameras'])}; layouts for "
                         f"{n}: {', '.join(k for k, v in LAYOUTS.items() if v[2] == n) or 'none'}")
    derived["layout"] = layout
    if layout != cfg.layout and "image_size" not in user:     # keep the per-view size, change the grid
        th, tw = tile_shape(cfg.layout, tuple(cfg.image_size))
        rows, cols, _ = LAYOUTS[layout]
        derived["image_size"] = [th * rows, tw * cols]
    return [f"{k}={json.dumps(v)}" for k, v in derived.items()]


def _model_for(stage: int, data: Path, config: str | None, init: str | None, overrides, seed: int, device: str):
    """(model, checkpoint meta): from ``init`` (a checkpoint directory: its config) or a fresh
    ``config`` (default tiny) fitted to the dataset's cameras and dims. ``init`` may also be a file:
    an official Cosmos-Predict2 Video2World checkpoint that the fresh model's video expert starts
    from (:func:`~deva_bench.models.deva.cosmos_load.load_cosmos_video`, strict key check)."""
    from deva_bench.models.deva.checkpoint import load_checkpoint
    from deva_bench.models.deva.config import get_config, override

    video_init = Path(init) if init and Path(init).is_file() else None
    if init and not video_init:
        if overrides:
            raise UsageError("--set cannot change the config of an --init checkpoint")
        model, _, meta = load_checkpoint(init, device=device)
        if config and config != model.cfg.name:
            raise UsageError(f"--config {config!r} but --init {init} holds config {model.cfg.name!r}")
        return model, meta
    base = get_config(config or "tiny")
    cfg = override(base, [*fit_to_dataset(base, dataset_spec(data), overrides), *(overrides or [])])
    if stage == 1 and not cfg.has_video:
        raise UsageError(f"variant {cfg.variant!r} has no video expert: train it with --stage 2 only")
    torch.manual_seed(seed)
    model = DevaModel(cfg).to(device)
    if video_init:
        from deva_bench.models.deva.cosmos_load import load_cosmos_video

        if not cfg.has_video:
            raise UsageError(f"--init {video_init}: variant {cfg.variant!r} has no video expert to load it into")
        report = load_cosmos_video(model.video, video_init)
        print(f"video expert from {video_init}: {report.loaded} tensors under {report.prefix or '(no prefix)'!r}")
        return model, {"video_init": {"path": str(video_init), "prefix": report.prefix, "tensors": report.loaded}}
    if stage == 2 and cfg.has_video:
        print("deva-bench: warning: stage 2 without --init: video expert and (frozen) decoders start untrained",
              file=sys.stderr)
    return model, {}


def _dataset_for(cfg, data: Path) -> EpisodeDataset:
    """The config's view of the npz episodes in ``data``, with its action/state dims checked."""
    from deva_bench.models.deva.config import delta_dims

    ds = EpisodeDataset(Path(data), tuple(cfg.cameras), cfg.layout, tuple(cfg.image_size),
                        cfg.predicted_frames, cfg.predicted_stride, cfg.action.chunk, norm=cfg.action_norm,
                        delta_dims=delta_dims(cfg.delta_mask), contiguous=cfg.latent_clip)
    for what, norm, want in (("actions", ds.action_norm, cfg.action.action_dim),
                             ("states", ds.state_norm, cfg.action.state_dim)):
        if len(norm.low) != want:
            raise UsageError(f"episodes have {len(norm.low)}-dim {what}, config {cfg.name!r} wants {want}")
    return ds


def _check_targets(cfg, ds: EpisodeDataset, stage: int) -> None:
    """Stage 1 trains the enabled decoders: their targets must be in every episode."""
    if stage != 1:
        return
    for name, have in (("affordance", ds.has_affordance), ("depth", ds.has_depth)):
        if getattr(cfg, name).enabled and not have:
            raise UsageError(f"config {cfg.name!r} trains the {name} decoder but the episodes have no "
                             f"{name}_<camera> targets for every camera; record them, or --set {name}.enabled=false")


def _resume_from(out: Path, stage: int, device: str):
    """(model, stats, meta) of the unfinished training of ``stage`` in ``out`` (its last resume state)."""
    from safetensors.torch import load_file

    from deva_bench.models.deva.checkpoint import check_state
    from deva_bench.models.deva.config import DevaConfig

    if not (out / STATE).is_file():
        what = "a finished training (nothing to resume)" if (out / CONFIG).is_file() else "no training to resume"
        raise UsageError(f"--resume: {out} holds {what}")
    doc = read_train_state(out)
    progress = doc["meta"].get("progress", {})
    if progress.get("stage") != stage:
        raise UsageError(f"--resume: {out} is a stage {progress.get('stage')} training, not stage {stage}")
    model = DevaModel(DevaConfig.from_dict(read_config(out)["config"])).to(device)
    try:
        found = load_file(str(out / doc["files"]["weights"]), device=device)
    except (OSError, ValueError) as e:
        raise UsageError(f"--resume {out}: unreadable weights ({e})") from None
    check_state(model.state_dict(), found, f"--resume {out}")
    model.load_state_dict(found)
    return model, doc["stats"], doc["meta"]


# -- periodic evaluation through the harness ----------------------------------------------------------
def eval_command(suite: str, checkpoint: Path, run_out: Path, args=None) -> list[str]:
    """The ``deva-bench run`` command line that evaluates ``checkpoint`` on ``suite`` into ``run_out``."""
    return [sys.executable, "-m", "deva_bench", "run", suite, "--policy", "deva", "--policy-arg",
            f"checkpoint={checkpoint}", "--out", str(run_out), "--no-progress", *(args or [])]


def check_eval(suite: str | None, every: int | None, args=None) -> None:
    """UsageError unless the evaluation options make a valid ``deva-bench run`` (before anything is written)."""
    if not every and not suite and not args:
        return
    if not every or every < 1 or not suite:
        raise UsageError("periodic evaluation needs both --eval-every N (N >= 1) and --eval SUITE")
    from deva_bench.commands.parser import build_parser
    from deva_bench.protocol import resolve_suites

    resolve_suites(suite)       # an unknown suite is a UsageError naming the valid ones
    bad = [a for a in (args or []) if a.split("=", 1)[0] in ("--policy", "--out", "--resume")
           or a.startswith("--policy-arg=checkpoint=")]
    if bad:
        raise UsageError(f"--eval-arg {bad[0]}: the training sets the policy, its checkpoint and --out itself")
    import contextlib as _c
    import io

    err = io.StringIO()
    try:
        with _c.redirect_stderr(err):
            build_parser().parse_args(eval_command(suite, Path("x"), Path("y"), args)[3:])
    except SystemExit:
        raise UsageError(f"--eval-arg {' '.join(args or [])}: not valid for deva-bench run "
                         f"({err.getvalue().strip().splitlines()[-1] if err.getvalue().strip() else 'bad arguments'})"
                         ) from None


def launch_eval(out: Path, step: int, model: DevaModel, state: dict, stats: dict, meta: dict, suite: str,
                args=None):
    """Snapshot ``state`` as checkpoint ``out/eval/step-<step>`` and start ``deva-bench run`` on it in
    the background (its output in ``run.log`` beside it); returns (record, process)."""
    import subprocess

    from deva_bench.models.deva.checkpoint import save_checkpoint

    snap = out / "eval" / f"step-{step + 1}"
    save_checkpoint(snap, model, stats, {**meta, "eval_of": str(out), "eval_step": step + 1}, state=state)
    run_out = snap / "run"
    log = open(snap / "run.log", "w")
    proc = subprocess.Popen(eval_command(suite, snap.resolve(), run_out.resolve(), args), stdout=log,
                            stderr=subprocess.STDOUT, cwd=Path.cwd())
    log.close()
    return {"step": step + 1, "checkpoint": str(snap), "run": str(run_out), "suite": suite}, proc


# -- the job behind `deva-bench train deva` ------------------------------------------------------------
def _prepare(model: DevaModel, phase, d):
    """The phase's model: unchanged on one process; sharded (a fresh replica of a model sharded for
    an earlier phase) over the processes of ``d``."""
    if not d.active:
        return model
    from torch.distributed.fsdp import FSDPModule

    from deva_bench.models.deva.distributed import full_model_state, shard

    if isinstance(model, FSDPModule):
        fresh = DevaModel(model.cfg)
        fresh.load_state_dict(full_model_state(model, d, everywhere=True))
        model = fresh.to(d.device)
    model.set_stage(phase)
    return shard(model, d)


def train_stage(stage: int, data: str | Path, *, config: str | None = None, init: str | None = None,
                out: str | Path | None = None, overrides=None, steps: int | None = None,
                batch: int | None = None, seed: int = 0, device: str = "cpu", log_every: int = 10,
                resume: bool = False, save_every: int | None = None, stop_after: int | None = None,
                accumulate: int | None = None, eval_every: int | None = None, eval_suite: str | None = None,
                eval_args=None, data_format: str = "auto", data_cache: str | Path | None = None) -> Path:
    """Train ``stage`` (1 or 2) on the npz episodes in ``data``; write and return the checkpoint dir.

    Default ``out``: ``checkpoints/deva_<config>_stage<N>``. Progress lines go to stdout.
    ``resume``: continue the unfinished training in ``out``. ``stop_after``: stop (as if killed)
    after that many steps of this call, leaving a resumable checkpoint (tests). ``batch`` is the
    micro-batch of one process; a step averages ``accumulate`` of them on each of the torchrun
    processes (``WORLD_SIZE``; FSDP, :mod:`~deva_bench.models.deva.distributed`): the global batch is
    batch x accumulate x processes. ``eval_every`` / ``eval_suite`` / ``eval_args``: every N steps of
    the stage, snapshot the weights and run ``deva-bench run SUITE`` on them in the background.
    ``data_format``: ``auto`` (detected), ``npz``, ``cosmos_policy`` or ``libero_hdf5``
    (:mod:`deva_bench.datasets.readers`); the HDF5 layouts are converted once into ``data_cache``."""
    from deva_bench.datasets.readers import FORMATS
    from deva_bench.models.deva import distributed as D

    data = Path(data)
    if not data.is_dir():
        raise UsageError(f"--data {data}: not a directory of episodes")
    if data_format not in ("auto", *FORMATS):
        raise UsageError(f"--data-format {data_format!r}: unknown; valid: auto, {', '.join(FORMATS)}")
    if accumulate is not None and accumulate < 1:
        raise UsageError(f"--accumulate {accumulate}: must be >= 1")
    check_eval(eval_suite, eval_every, eval_args)
    if config and not resume:
        from deva_bench.models.deva.config import get_config

        get_config(config)          # an unknown config name before the data is read
    out = Path(out or f"checkpoints/deva_{config or 'tiny'}_stage{stage}")
    d = D.init_from_env(device)
    try:
        data = _episodes_dir(data, data_format, data_cache, d)
        return _train_stage(stage, data, out, d, config=config, init=init, overrides=overrides, steps=steps,
                            batch=batch, seed=seed, log_every=log_every, resume=resume, save_every=save_every,
                            stop_after=stop_after, accumulate=accumulate, eval_every=eval_every,
                            eval_suite=eval_suite, eval_args=eval_args)
    finally:
        D.close(d)


def _episodes_dir(data: Path, fmt: str, cache, d) -> Path:
    """The npz episode directory of ``data`` (:func:`deva_bench.datasets.readers.prepare`): rank 0
    converts, the others then find the conversion done."""
    from deva_bench.datasets.readers import prepare

    if d.main:
        path, found = prepare(data, fmt, cache)
        if found != "npz":
            print(f"reading {found} data from {data} as npz episodes in {path}")
    d.barrier()
    if not d.main:
        path, _ = prepare(data, fmt, cache)
    return path


def _train_stage(stage, data, out, d, *, config, init, overrides, steps, batch, seed, log_every, resume,
                 save_every, stop_after, accumulate, eval_every, eval_suite, eval_args) -> Path:
    from deva_bench.models.deva import distributed as D
    from deva_bench.models.deva.checkpoint import save_checkpoint

    device = d.device
    say = print if d.main else (lambda *a, **k: None)
    if resume:
        if init or overrides or config:
            raise UsageError("--resume continues the run in --out with its own config: drop --init/--config/--set")
        model, stats, meta = _resume_from(out, stage, device)
    else:
        if (out / STATE).is_file():
            raise UsageError(f"--out {out} holds an unfinished training: pass --resume to continue it, or "
                             "choose another --out")
        model, meta = _model_for(stage, data, config, init, overrides, seed, device)
        stats = None
    cfg = model.cfg
    tc = cfg.train
    if steps is not None or batch is not None or save_every is not None:
        tc = dataclasses.replace(tc, steps=steps or tc.steps, batch=batch or tc.batch,
                                 save_every=tc.save_every if save_every is None else save_every)
        cfg = model.cfg = dataclasses.replace(cfg, train=tc)
    if resume:      # the data position is a global batch: keep it, whatever the process count
        saved = saved_global_batch(read_train_state(out), tc.batch)
        if accumulate is None:
            accumulate, rest = divmod(saved["global"], tc.batch * d.world)
            if rest or accumulate < 1:
                raise UsageError(f"--resume: the run's global batch is {saved['global']} (batch {saved['batch']} x "
                                 f"accumulate {saved['accumulate']} x {saved['processes']} process(es)); batch "
                                 f"{tc.batch} on {d.world} process(es) cannot make it: pass --batch/--accumulate")
        if tc.batch * accumulate * d.world != saved["global"]:
            raise UsageError(f"--resume: the run's global batch is {saved['global']}, batch {tc.batch} x accumulate "
                             f"{accumulate} x {d.world} process(es) is {tc.batch * accumulate * d.world}")
    accumulate = accumulate or 1
    if stage == 1 and not cfg.has_video:
        raise UsageError(f"variant {cfg.variant!r} has no video expert: train it with --stage 2 only")
    ds = _dataset_for(cfg, data)
    if stats is not None and json.loads(json.dumps(ds.stats())) != stats:
        raise UsageError(f"--resume: the episodes in {data} are not the ones this training started on")
    _check_targets(cfg, ds, stage)
    train_idx, val_idx = ds.split(tc.val_fraction, seed)
    n_val = len({ds.index[i][0] for i in val_idx})
    gb = tc.batch * accumulate * d.world
    say(f"deva train stage {stage}: config {cfg.name} ({', '.join(f'{k}={v}' for k, v in cfg.summary().items())}), "
        f"{len(ds.episodes)} episodes ({n_val} held out), {len(train_idx)} training samples, "
        f"cameras {list(cfg.cameras)} ({cfg.layout}), action {cfg.action.action_dim}, state {cfg.action.state_dim}, "
        f"affordance={'yes' if ds.has_affordance else 'no'}, depth={'yes' if ds.has_depth else 'no'}, "
        f"{tc.steps} steps x batch {tc.batch}"
        + (f" x accumulate {accumulate} x {d.world} process(es) = global batch {gb}" if gb != tc.batch else ""))

    trainable_tok = getattr(model.tokenizer, "trainable", False) and cfg.tokenizer.steps > 0
    tokenizer_done = "steps" in meta.get("tokenizer", {}) or bool(meta.get("stages_done"))
    phases = [("tokenizer", cfg.tokenizer.steps)] if trainable_tok and not tokenizer_done else []
    phases.append((stage, tc.steps))
    progress = meta.get("progress") or {}
    history = read_history(out) if resume else []
    budget, last_plot = [stop_after], [time.perf_counter()]
    evals, procs = list(meta.get("evals", [])), []
    if d.main:
        out.mkdir(parents=True, exist_ok=True)
    d.barrier()

    for phase, n_steps in phases:
        key = "tokenizer" if phase == "tokenizer" else f"stage{phase}"
        if key in progress.get("phases_done", []):
            continue
        model = _prepare(model, phase, d)
        sampler = BatchSampler(ds, train_idx, tc.batch, seed + (7 if phase == "tokenizer" else 0), device,
                               accumulate=accumulate, world=d.world, rank=d.rank)
        optimizer = None
        start = 0
        if resume and progress.get("phase") == key:
            torch.manual_seed(seed)
            optimizer = make_optimizer(model, phase, n_steps)
            start = load_train_state(out, optimizer[1], optimizer[2], sampler, model=model, params=optimizer[0],
                                     dist=d)
            history = [r for r in history if r.get("phase") != key or r["step"] < start]
            say(f"resuming {key} at step {start} of {n_steps}")
        else:   # the same held-out samples before training: what an untrained decoder / expert scores
            meta = {**meta, key: {"heldout_start": heldout(model, ds, val_idx, phase, device=device)}}
            say(_describe_heldout(meta[key]["heldout_start"], n_val).replace("held-out", "held-out at start", 1))
        t_phase = time.perf_counter()

        def log(step, rec, key=key, n_steps=n_steps):
            rec["phase"] = key
            history.append(rec)
            if step % log_every == 0 or step == n_steps - 1:
                terms = " ".join(f"{k}={rec[k]:.4f}" for k in LOG_TERMS if k in rec)
                label = "tokenizer step" if key == "tokenizer" else "step"
                say(f"{label} {step:5d} {terms} lr={rec['lr']:.2e} ({rec['seconds']:.2f}s)", flush=True)

        def on_step(step, opt, sched, key=key, n_steps=n_steps, sampler=sampler, phase=phase):
            last = step == n_steps - 1
            every = tc.save_every
            stopping = budget[0] is not None and budget[0] <= 1
            if budget[0] is not None:
                budget[0] -= 1
            evaluate = eval_every and phase != "tokenizer" and (step + 1) % eval_every == 0
            saving = not last and (stopping or (every and (step + 1) % every == 0))
            if saving or evaluate:
                weights = D.full_model_state(model, d)          # collective: every rank
            if evaluate and d.main:
                rec, proc = launch_eval(out, step, model, weights, ds.stats(), meta, eval_suite, eval_args)
                evals.append(rec)
                procs.append((rec, proc))
                say(f"evaluating step {step + 1} on {eval_suite} in the background: {rec['run']}")
            if saving:
                optim_state = D.full_optimizer_state(model, opt, opt.param_groups[0]["params"], d)
                now = {**meta, "evals": evals, "progress": {"stage": stage, "phase": key, "step": step,
                                                            "phases_done": progress.get("phases_done", [])}}
                if d.main:
                    write_history(out, history)
                    save_checkpoint(out, model, ds.stats(), now, state=weights)   # for inspection
                    save_train_state(out, key, step, model, opt, sched, sampler, now, ds.stats(), weights=weights,
                                     optim_state=optim_state)
                    if stopping or time.perf_counter() - last_plot[0] > 30:
                        plot_history(history, out / PLOT)
                        last_plot[0] = time.perf_counter()
                d.barrier()
            if stopping and not last:
                raise _Stopped(step)

        try:
            hist = train(model, sampler, phase, n_steps, seed=seed, log=log, start=start, optimizer=optimizer,
                         on_step=on_step, desc=key, dist=d)
        except _Stopped as s:
            say(f"stopped after step {s.step}: resume with --resume --out {out}")
            _wait_evals(procs)
            return out
        res = heldout(model, ds, val_idx, phase, device=device)
        say(_describe_heldout(res, n_val))
        record = {**meta.get(key, {}), "steps": n_steps, "batch": tc.batch, "seed": seed, "data": str(data),
                  "seconds": round(time.perf_counter() - t_phase, 2),
                  "first_loss": next((r["total"] for r in history if r.get("phase") == key), None),
                  "last_loss": hist[-1]["total"] if hist else None, "heldout": res, "heldout_episodes": n_val}
        if gb != tc.batch:
            record.update(accumulate=accumulate, processes=d.world, global_batch=gb)
        meta = {**meta, key: record}
        progress = {"stage": stage, "phase": None, "step": -1,
                    "phases_done": [*progress.get("phases_done", []), key]}
        resume = False
    meta.pop("progress", None)
    _wait_evals(procs)
    meta = {**meta, "variant": cfg.summary(), "stages_done": sorted(set(meta.get("stages_done", [])) | {stage})}
    if evals:
        meta["evals"] = evals
    weights = D.full_model_state(model, d)
    if d.main:
        write_history(out, history)
        save_checkpoint(out, model, ds.stats(), meta, state=weights)
        for f in [out / STATE, *out.glob("resume-*.safetensors")]:     # finished: nothing to resume
            f.unlink(missing_ok=True)
        plot_history(history, out / PLOT)
    d.barrier()
    say(f"wrote {out} ({json.dumps(meta[f'stage{stage}'])})")
    return out


def _wait_evals(procs) -> None:
    """Wait for the background evaluations; each record gets its exit status."""
    for rec, proc in procs:
        rec["returncode"] = proc.wait()
    procs.clear()


class _Stopped(Exception):
    def __init__(self, step: int):
        super().__init__(step)
        self.step = step
