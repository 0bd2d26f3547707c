"""``deva-bench train deva --config tiny --stage 1|2 --data DIR``: train DeVA on npz episodes.

Stage 1: video expert + affordance/depth decoders. Stage 2 (usually ``--init`` a stage-1
checkpoint): adds the action expert and fusion, decoders frozen. Writes a checkpoint directory
(model.safetensors + config.json). Episode format: docs/deva.md.
"""
from __future__ import annotations

from pathlib import Path

from deva_bench.errors import UsageError

HELP = "train a model on recorded npz episodes (deva: two-stage, see docs/deva.md)"
MODELS = ("deva",)


def add_arguments(p):
    p.add_argument("model", help=f"what to train: {', '.join(MODELS)}")
    p.add_argument("--config", default=None, help="model config: tiny | paper | paper_robocasa | paper_yam (default: tiny, or --init's)")
    p.add_argument("--stage", type=int, choices=[1, 2], required=True, help="1: video + decoders; 2: + action expert")
    p.add_argument("--data", required=True, help="directory of episode .npz files")
    p.add_argument("--init", default=None, help="checkpoint directory to start from (stage 2: the stage-1 result)")
    p.add_argument("--out", default=None, help="checkpoint directory to write (default checkpoints/deva_<config>_stage<N>)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", default=None,
                   help="override a config value, e.g. tokenizer.path=/models/cosmos text.path=/models/t5")
    p.add_argument("--steps", type=int, default=None, help="optimiser steps (default: the config's)")
    p.add_argument("--batch", type=int, default=None, help="batch size (default: the config's)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.add_argument("--log-every", type=int, default=10)
    p.add_argument("--variant", default=None, choices=["decoupled", "unified", "action_only", "goal_image"],
                   help="ablation variant (= --set variant=...; other switches: --set affordance.enabled=false, "
                        "depth.enabled=false, video_features=final_step, freeze_video=true, delta_mask=[6,-1,6,-1], "
                        "action_norm=percentile)")
    p.add_argument("--resume", action="store_true", help="continue the unfinished training in --out")
    p.add_argument("--save-every", type=int, default=None, help="steps between resumable checkpoints")


def main(args) -> int:
    if args.model not in MODELS:
        raise UsageError(f"unknown model {args.model!r} to train; valid: {', '.join(MODELS)}")
    if not Path(args.data).is_dir():
        raise UsageError(f"--data {args.data}: not a directory of episode .npz files")
    from deva_bench.policy.deva import _import_torch

    torch = _import_torch()
    if args.threads:
        torch.set_num_threads(args.threads)
    from deva_bench.models.deva.train import train_stage

    overrides = [*(args.set or []), *([f"variant={args.variant}"] if args.variant else [])]
    train_stage(args.stage, args.data, config=args.config, init=args.init, out=args.out, overrides=overrides or None,
                steps=args.steps, batch=args.batch, seed=args.seed, device=args.device, log_every=args.log_every,
                resume=args.resume, save_every=args.save_every)
    return 0
