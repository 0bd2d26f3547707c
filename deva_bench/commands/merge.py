"""``deva-bench merge RUN... --out DIR``: merge shards of one evaluation into one run."""
from __future__ import annotations

HELP = "merge runs (e.g. --shard i/n pieces) into one run, de-duplicated by episode key"


def add_arguments(p):
    p.add_argument("runs", nargs="+", metavar="RUN", help="run directories or run ids")
    p.add_argument("--out", required=True, help="new run directory for the merged run")


def main(args) -> int:
    from deva_bench.runner.merge import merge_runs
    from deva_bench.store import read_episodes, read_manifest

    out = merge_runs(args.runs, args.out)
    man = read_manifest(out)
    n = len(read_episodes(out))
    print(f"merged {len(args.runs)} runs into {out}: {n}/{man.n_episodes} episodes ({man.status})")
    return 0
