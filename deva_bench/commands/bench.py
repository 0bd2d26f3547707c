"""``deva-bench bench --mode MODE``: run one measurement and print its result as JSON.

Each mode is a function ``name(**kwargs) -> dict`` in ``deva_bench/bench/<area>.py``; add a mode by
adding a line to ``MODES``. Function arguments are passed as ``--arg KEY=VALUE`` (plus ``--n``).
"""
from __future__ import annotations

import json

HELP = ("measure harness overheads (e.g. --mode remote: latency added by the websocket protocol; "
        "--mode render: lazy rendering vs an official-style LIBERO loop; --mode dataset-memory: DeVA training "
        "data RSS, eager vs lazy)")

MODES = {
    "remote": "deva_bench.bench.remote:bench_remote",
    "execution": "deva_bench.bench.execution:bench_execution",
    "metaworld": "deva_bench.bench.metaworld:bench_metaworld",
    "record": "deva_bench.bench.record:bench_record",
    "deva": "deva_bench.bench.deva:bench_deva",
    "deva-params": "deva_bench.bench.deva:bench_deva_params",
    "render": "deva_bench.bench.render:bench_render",
    "render-threads": "deva_bench.bench.render:bench_render_threads",
    "dataset-memory": "deva_bench.bench.dataset:bench_dataset_memory",
}


def add_arguments(p):
    p.add_argument("suite", nargs="?", help="suite to measure (LIBERO: --mode execution; Meta-World: --mode metaworld)")
    p.add_argument("--mode", choices=sorted(MODES), help="what to measure (default: from SUITE / --policy / --record)")
    p.add_argument("--policy", choices=["remote"], help="`--policy remote`: same as --mode remote")
    p.add_argument("--record", choices=["rerun", "video"], help="recording overhead: same as --mode record --arg kind=...")
    p.add_argument("--n", type=int, default=None, help="number of repetitions (mode default if unset)")
    p.add_argument("--max-steps", type=int, default=None, help="step cap per episode (modes that run episodes)")
    p.add_argument("--arg", action="append", metavar="KEY=VALUE", help="a keyword argument of the mode's function")
    p.add_argument("--json", metavar="PATH", help="also write the result to PATH (its folder must exist)")


def main(args) -> int:
    from deva_bench.commands.options import check_output_file
    from deva_bench.errors import UsageError
    from deva_bench.policy.registry import parse_policy_args
    from deva_bench.registry import load_ref

    check_output_file(args.json, "--json")
    if args.n is not None and args.n < 1:
        raise UsageError(f"--n must be >= 1, got {args.n}")
    kwargs = parse_policy_args(args.arg, flag="--arg")
    mode = args.mode
    if args.policy == "remote":
        mode = mode or "remote"
    if args.record:
        mode = mode or "record"
        kwargs.setdefault("kind", args.record)
    if args.suite:
        from deva_bench.protocol import load_suite

        sim = load_suite(args.suite).simulator
        mode = mode or {"libero": "execution", "metaworld": "metaworld"}.get(sim)
        if mode is None:
            raise UsageError(f"bench has no mode for {sim} suites; use --mode {{{','.join(sorted(MODES))}}}")
        if mode in ("execution", "record", "render", "render-threads"):
            kwargs.setdefault("suite", args.suite)
    if mode is None:
        raise UsageError(f"give SUITE, --policy remote, --record KIND or --mode {{{','.join(sorted(MODES))}}}")
    if args.n is not None:
        kwargs["n"] = args.n
    if args.max_steps is not None:
        if args.max_steps < 1:
            raise UsageError(f"--max-steps must be >= 1, got {args.max_steps}")
        kwargs["max_steps"] = args.max_steps
    fn = load_ref(MODES[mode])
    try:
        result = fn(**kwargs)
    except TypeError as e:
        raise UsageError(f"bench --mode {mode}: bad --arg {sorted(kwargs)}: {e}") from None
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        with open(args.json, "w") as f:
            f.write(text + "\n")
    return 0
