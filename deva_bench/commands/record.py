"""``deva-bench record SUITE --policy NAME --out DIR``: roll a policy out (e.g. the scripted experts)
and write each episode as a training episode (npz; format in docs/datasets.md)."""
from __future__ import annotations

from pathlib import Path

from deva_bench.errors import UsageError

GUIDANCE_WRAPPER = "deva_bench.datasets.probe:wrap"   # adds obs["guidance"] in the env's process
HELP = "write a policy's episodes as a training dataset (one npz per episode, docs/datasets.md)"


def add_arguments(p) -> None:
    from deva_bench.commands.run import add_run_arguments

    add_run_arguments(p)
    p.add_argument("--keep", choices=("success", "all"), default="success",
                   help="which episodes to write (default: successful ones only)")
    p.add_argument("--no-guidance", action="store_true",
                   help="write no affordance/depth targets (default: from the MuJoCo simulator, docs/deva.md)")


def main(args) -> int:
    from deva_bench.commands.run import config_from_args, finish
    from deva_bench.datasets.recorder import DatasetRecorder
    from deva_bench.protocol import resolve_suites
    from deva_bench.runner.run import run_evaluation

    if args.resume:
        raise UsageError("record does not resume; record into a new --out DIR")
    if not args.out:
        raise UsageError("give --out DIR (where the npz episodes go)")
    wrappers = () if args.no_guidance else (GUIDANCE_WRAPPER,)
    cfg = config_from_args(args, command="record", env_wrappers=wrappers)
    protocols = resolve_suites(cfg.suite)
    if wrappers:
        from deva_bench.datasets.probe import check_supported

        check_supported(protocols, cfg.sim_python)
    recorder = DatasetRecorder(Path(args.out), keep=args.keep, protocols={p.name: p for p in protocols})
    run_dir = run_evaluation(cfg, out=args.out, progress=not args.no_progress,
                             recorder_factory=lambda _run_dir: recorder)
    recorder.write_index(run_dir, protocols, cfg.policy)
    print(f"wrote {len(recorder.entries)} episodes to {run_dir}")
    return finish(run_dir, args)
