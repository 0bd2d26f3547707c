"""Find a run directory from a path or a run id under ``results/runs``."""
from __future__ import annotations

from pathlib import Path

from deva_bench.errors import UsageError, suggest
from deva_bench.paths import runs_dir
from deva_bench.store.manifest import MANIFEST_FILE


def resolve_run(arg: str) -> Path:
    """``arg`` as a directory holding manifest.json, else ``<runs dir>/<arg>``; UsageError otherwise."""
    for cand in (Path(arg), runs_dir() / str(arg)):
        if (cand / MANIFEST_FILE).is_file():
            return cand
    known = sorted(p.name for p in runs_dir().glob("*") if (p / MANIFEST_FILE).is_file()) if runs_dir().is_dir() else []
    hint = suggest(str(arg), known) if known else ""
    listed = f" Runs in {runs_dir()}: {', '.join(known[-10:])}" if known else f" (no runs in {runs_dir()})"
    raise UsageError(f"{str(arg)!r} is not a run directory (no {MANIFEST_FILE}).{hint}{listed}")


def episode_problems(run_dir: str | Path) -> list[str]:
    """Lines of ``episodes.jsonl`` that were skipped because they are not episode records."""
    from deva_bench.store.episodes import scan_episodes

    return scan_episodes(run_dir).problems()
