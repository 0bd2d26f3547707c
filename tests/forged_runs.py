"""Run folders made with the real planner, manifest and store, but without running a simulator:
the episodes are made up. For tests of the run folder (store, manifest, lock, resume checks)."""
from __future__ import annotations

from pathlib import Path

from deva_bench.runner.run import RunConfig, build_manifest, plan_run
from deva_bench.store import EpisodeStore, write_manifest
from deva_bench.types import EpisodeResult

LIBERO = dict(suite="libero_spatial", policy="zero", tasks="0-2", rollouts=3, seeds=(0,), max_steps=8)
METAWORLD = dict(suite="metaworld_mt50_state", policy="scripted", tasks="43", rollouts=2, seeds=(0,), max_steps=5)


def forge_run(run_dir: Path, n_done: int | None = None, status: str = "complete", **config) -> Path:
    """A run folder for ``RunConfig(**config)`` whose first ``n_done`` episodes (all if None) are
    written as finished (odd episodes succeed)."""
    plan = plan_run(RunConfig(**config))
    plan.policy.close()
    run_dir.mkdir(parents=True, exist_ok=True)
    manifest = build_manifest(plan, run_dir.name, run_dir)
    manifest.status = status
    write_manifest(run_dir, manifest)
    keys = plan.keys if n_done is None else plan.keys[:n_done]
    with EpisodeStore(run_dir) as store:
        for k in keys:
            store.append(EpisodeResult(k, k.episode % 2 == 1, 8, 0.5, k.episode))
    return run_dir


def lines(run_dir: Path) -> list[str]:
    return (run_dir / "episodes.jsonl").read_text().splitlines()
