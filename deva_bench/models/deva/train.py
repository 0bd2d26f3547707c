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
    """Random batches (with replacement) from ``indices`` of ``ds``, reproducible from ``seed``;
    its RNG state is part of the resume state."""

    def __init__(self, ds: EpisodeDataset, indices: list[int], batch: int, seed: int, device: str = "cpu"):
        self.ds, self.indices, self.batch, self.device = ds, list(indices), batch, device
        self.rng = np.random.default_rng(seed)

    def __call__(self, step: int) -> Batch:
        idx = self.rng.integers(len(self.indices), size=self.batch)
        return collate([self.ds.sample(self.indices[int(i)]) for i in idx], self.device)


def dataset_batches(ds: EpisodeDataset, batch: int, seed: int, device: str = "cpu") -> BatchSampler:
    """Random batches over every sample of ``ds``."""
    return BatchSampler(ds, list(range(len(ds))), batch, seed, device)


def make_optimizer(model: DevaModel, stage, steps: int):
    """(params, AdamW, LambdaLR) for a phase of ``steps`` steps (``decay_end`` 0 = the phase's end)."""
    tc = model.cfg.train
    params = model.set_stage(stage)
    if not params:
        raise UsageError(f"phase {stage!r} of config {model.cfg.name!r} has nothing to train")
    opt = torch.optim.AdamW(params, lr=tc.lr, betas=tuple(tc.betas), eps=tc.eps, weight_decay=tc.weight_decay)
    decay_end = tc.decay_end or steps
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: lr_factor(s, min(tc.warmup, max(steps - 1, 0)), decay_end, tc.decay_to, tc.hold))
    return params, opt, sched


def train(model: DevaModel, batches: Callable[[int], Batch], stage, steps: int, seed: int = 0,
          log: Callable[[int, dict], None] | None = None, *, start: int = 0, optimizer=None,
          on_step: Callable[[int, object, object], None] | None = None, desc: str | None = None) -> list[dict]:
    """Run optimiser steps ``start`` .. ``steps - 1`` of ``stage`` (``"tokenizer"``, 1 or 2);
    ``batches(step)`` gives each step's Batch. ``optimizer``: a (params, opt, sched) to continue
    (resume); ``on_step(step, opt, sched)`` runs after every step (checkpointing).

    Returns one dict of loss values per step run."""
    from tqdm import tqdm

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
    bar = tqdm(total=steps, initial=start, desc=desc or f"stage {stage}", disable=None, leave=False,
               file=sys.stderr, dynamic_ncols=True)
    try:
        for step in range(start, steps):
            t0 = time.perf_counter()
            batch = batches(step)
            with autocast:
                losses = model.losses(batch, stage)
            if not torch.isfinite(losses["total"]):
                bad = ", ".join(k for k, v in losses.items() if not torch.isfinite(v))
                raise DevaError(f"phase {stage} step {step}: the loss is not finite ({bad}); check the episodes' "
                                "targets and the learning rate")
            opt.zero_grad(set_to_none=True)
            losses["total"].backward()
            gnorm = torch.nn.utils.clip_grad_norm_(params, tc.grad_clip)
            lr = opt.param_groups[0]["lr"]          # the rate this step used
            opt.step()
            sched.step()
            rec = {k: float(v.detach()) for k, v in losses.items()}
            rec.update(step=step, grad_norm=float(gnorm), lr=lr, seconds=time.perf_counter() - t0)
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
                     meta: dict, stats: dict) -> None:
    """The resume state of ``step``: ``resume-<phase>-<step>.weights/.optimizer.safetensors`` (weights;
    AdamW moments and the torch RNG), then ``train_state.json`` naming them (step, scheduler, param
    groups, the batch sampler's RNG, meta, stats): the JSON is the commit point, so a kill at any
    moment leaves the previous consistent state. No pickle."""
    from safetensors.torch import save_file

    sd = opt.state_dict()
    tensors, scalars = {"rng.torch": torch.get_rng_state()}, {}
    for pid, st in sd["state"].items():
        for k, v in st.items():
            if torch.is_tensor(v):
                tensors[f"state.{pid}.{k}"] = v.detach().to("cpu").contiguous()
            else:
                scalars[f"{pid}.{k}"] = v
    tag = f"resume-{phase}-{step}"
    files = {"weights": f"{tag}.weights.safetensors", "optimizer": f"{tag}.optimizer.safetensors"}
    weights = {k: v.detach().to("cpu").contiguous() for k, v in model.state_dict().items()}
    for name, data in (("weights", weights), ("optimizer", tensors)):
        tmp = out / (files[name] + ".tmp")
        save_file(data, str(tmp), metadata={"step": str(step)})
        tmp.replace(out / files[name])
    write_json(out / STATE, {"phase": phase, "step": step, "files": files, "param_groups": sd["param_groups"],
                             "scalars": scalars, "scheduler": sched.state_dict(),
                             "numpy_rng": sampler.rng.bit_generator.state, "meta": meta, "stats": stats})
    for f in out.glob("resume-*.safetensors"):
        if f.name not in files.values():
            f.unlink(missing_ok=True)


def read_train_state(out: Path) -> dict:
    try:
        return json.loads((out / STATE).read_text())
    except (OSError, ValueError) as e:
        raise UsageError(f"--resume {out}: unreadable {STATE} ({e})") from None


def load_train_state(out: Path, opt, sched, sampler: BatchSampler) -> int:
    """Restore the optimizer, scheduler and RNG states of :func:`save_train_state`; returns the next step."""
    from safetensors.torch import load_file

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
        opt.load_state_dict({"state": state, "param_groups": doc["param_groups"]})
    except (ValueError, KeyError) as e:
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


# -- the job behind `deva-bench train deva` ------------------------------------------------------------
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
    """(model, stats or None, checkpoint meta): from ``init`` (its config) or a fresh ``config``
    (default tiny) fitted to the dataset's cameras and dims."""
    from deva_bench.models.deva.checkpoint import load_checkpoint
    from deva_bench.models.deva.config import get_config, override

    if init:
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
    if stage == 2 and cfg.has_video:
        print("deva-bench: warning: stage 2 without --init: video expert and (frozen) decoders start untrained",
              file=sys.stderr)
    return model, {}


def _dataset_for(cfg, data: Path) -> EpisodeDataset:
    """The config's view of the npz episodes in ``data``, with its action/state dims checked."""
    from deva_bench.models.deva.config import delta_dims

    ds = EpisodeDataset(Path(data), tuple(cfg.cameras), cfg.layout, tuple(cfg.image_size),
                        cfg.predicted_frames, cfg.predicted_stride, cfg.action.chunk, norm=cfg.action_norm,
                        delta_dims=delta_dims(cfg.delta_mask))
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


def train_stage(stage: int, data: str | Path, *, config: str | None = None, init: str | None = None,
                out: str | Path | None = None, overrides=None, steps: int | None = None,
                batch: int | None = None, seed: int = 0, device: str = "cpu", log_every: int = 10,
                resume: bool = False, save_every: int | None = None, stop_after: int | None = None) -> Path:
    """Train ``stage`` (1 or 2) on the npz episodes in ``data``; write and return the checkpoint dir.

    Default ``out``: ``checkpoints/deva_<config>_stage<N>``. Progress lines go to stdout.
    ``resume``: continue the unfinished training in ``out``. ``stop_after``: stop (as if killed)
    after that many steps of this call, leaving a resumable checkpoint (tests)."""
    from deva_bench.models.deva.checkpoint import save_checkpoint

    data = Path(data)
    if not data.is_dir():
        raise UsageError(f"--data {data}: not a directory of episode .npz files")
    out = Path(out or f"checkpoints/deva_{config or 'tiny'}_stage{stage}")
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
    if stage == 1 and not cfg.has_video:
        raise UsageError(f"variant {cfg.variant!r} has no video expert: train it with --stage 2 only")
    ds = _dataset_for(cfg, data)
    if stats is not None and json.loads(json.dumps(ds.stats())) != stats:
        raise UsageError(f"--resume: the episodes in {data} are not the ones this training started on")
    _check_targets(cfg, ds, stage)
    train_idx, val_idx = ds.split(tc.val_fraction, seed)
    n_val = len({ds.index[i][0] for i in val_idx})
    print(f"deva train stage {stage}: config {cfg.name} ({', '.join(f'{k}={v}' for k, v in cfg.summary().items())}), "
          f"{len(ds.episodes)} episodes ({n_val} held out), {len(train_idx)} training samples, "
          f"cameras {list(cfg.cameras)} ({cfg.layout}), action {cfg.action.action_dim}, state {cfg.action.state_dim}, "
          f"affordance={'yes' if ds.has_affordance else 'no'}, depth={'yes' if ds.has_depth else 'no'}, "
          f"{tc.steps} steps x batch {tc.batch}")

    trainable_tok = getattr(model.tokenizer, "trainable", False) and cfg.tokenizer.steps > 0
    tokenizer_done = "steps" in meta.get("tokenizer", {}) or bool(meta.get("stages_done"))
    phases = [("tokenizer", cfg.tokenizer.steps)] if trainable_tok and not tokenizer_done else []
    phases.append((stage, tc.steps))
    progress = meta.get("progress") or {}
    history = read_history(out) if resume else []
    budget, last_plot = [stop_after], [time.perf_counter()]
    out.mkdir(parents=True, exist_ok=True)

    for phase, n_steps in phases:
        key = "tokenizer" if phase == "tokenizer" else f"stage{phase}"
        if key in progress.get("phases_done", []):
            continue
        sampler = BatchSampler(ds, train_idx, tc.batch, seed + (7 if phase == "tokenizer" else 0), device)
        optimizer = None
        start = 0
        if resume and progress.get("phase") == key:
            torch.manual_seed(seed)
            optimizer = make_optimizer(model, phase, n_steps)
            start = load_train_state(out, optimizer[1], optimizer[2], sampler)
            history = [r for r in history if r.get("phase") != key or r["step"] < start]
            print(f"resuming {key} at step {start} of {n_steps}")
        else:   # the same held-out samples before training: what an untrained decoder / expert scores
            meta = {**meta, key: {"heldout_start": heldout(model, ds, val_idx, phase, device=device)}}
            print(_describe_heldout(meta[key]["heldout_start"], n_val).replace("held-out", "held-out at start", 1))
        t_phase = time.perf_counter()

        def log(step, rec, key=key, n_steps=n_steps):
            rec["phase"] = key
            history.append(rec)
            if step % log_every == 0 or step == n_steps - 1:
                terms = " ".join(f"{k}={rec[k]:.4f}" for k in LOG_TERMS if k in rec)
                label = "tokenizer step" if key == "tokenizer" else "step"
                print(f"{label} {step:5d} {terms} lr={rec['lr']:.2e} ({rec['seconds']:.2f}s)", flush=True)

        def on_step(step, opt, sched, key=key, n_steps=n_steps, sampler=sampler):
            last = step == n_steps - 1
            every = tc.save_every
            stopping = budget[0] is not None and budget[0] <= 1
            if budget[0] is not None:
                budget[0] -= 1
            if not last and (stopping or (every and (step + 1) % every == 0)):
                now = {**meta, "progress": {"stage": stage, "phase": key, "step": step,
                                            "phases_done": progress.get("phases_done", [])}}
                write_history(out, history)
                save_checkpoint(out, model, ds.stats(), now)        # for inspection; resume reads the state below
                save_train_state(out, key, step, model, opt, sched, sampler, now, ds.stats())
                if stopping or time.perf_counter() - last_plot[0] > 30:
                    plot_history(history, out / PLOT)
                    last_plot[0] = time.perf_counter()
            if stopping and not last:
                raise _Stopped(step)

        try:
            hist = train(model, sampler, phase, n_steps, seed=seed, log=log, start=start, optimizer=optimizer,
                         on_step=on_step, desc=key)
        except _Stopped as s:
            print(f"stopped after step {s.step}: resume with --resume --out {out}")
            return out
        res = heldout(model, ds, val_idx, phase, device=device)
        print(_describe_heldout(res, n_val))
        record = {**meta.get(key, {}), "steps": n_steps, "batch": tc.batch, "seed": seed, "data": str(data),
                  "seconds": round(time.perf_counter() - t_phase, 2),
                  "first_loss": next((r["total"] for r in history if r.get("phase") == key), None),
                  "last_loss": hist[-1]["total"] if hist else None, "heldout": res, "heldout_episodes": n_val}
        meta = {**meta, key: record}
        progress = {"stage": stage, "phase": None, "step": -1,
                    "phases_done": [*progress.get("phases_done", []), key]}
        resume = False
    meta.pop("progress", None)
    meta = {**meta, "variant": cfg.summary(), "stages_done": sorted(set(meta.get("stages_done", [])) | {stage})}
    write_history(out, history)
    save_checkpoint(out, model, ds.stats(), meta)
    for f in [out / STATE, *out.glob("resume-*.safetensors")]:     # finished: nothing to resume
        f.unlink(missing_ok=True)
    plot_history(history, out / PLOT)
    print(f"wrote {out} ({json.dumps(meta[f'stage{stage}'])})")
    return out


class _Stopped(Exception):
    def __init__(self, step: int):
        super().__init__(step)
        self.step = step
