"""``deva-bench record SUITE --policy NAME --out DIR``: roll a policy out (e.g. the scripted experts)
and write each episode as a training episode (npz; format in docs/datasets.md)."""
from __future__ import annotations

from pathlib import Path

from deva_bench.errors import UsageError

HELP = "write a policy's episodes as a training dataset (one npz per episode, docs/datasets.md)"


def add_arguments(p) -> None:
    from deva_bench.commands.run import add_run_arguments

    add_run_arguments(p)
    p.add_argument("--keep", choices=("success", "all"), default="success",
                   help="which episodes to write (default: successful ones only)")


def main(args) -> int:
    from deva_bench.commands.run import config_from_args, finish
    from deva_bench.datasets.recorder import DatasetRecorder
    from deva_bench.protocol import resolve_suites
    from deva_bench.runner.run import run_evaluation

    if args.resume:
        raise UsageError("record does not resume; record into a new --out DIR")
    if not args.out:
        raise UsageError("give --out DIR (where the npz episodes go)")
    cfg = config_from_args(args, command="record")
    protocols = resolve_suites(cfg.suite)
    recorder = DatasetRecorder(Path(args.out), keep=args.keep)
    run_dir = run_evaluation(cfg, out=args.out, progress=not args.no_progress,
                             recorder_factory=lambda _run_dir: recorder)
    recorder.write_index(run_dir, protocols, cfg.policy)
    print(f"wrote {len(recorder.entries)} episodes to {run_dir}")
    return finish(run_dir, args)
