"""Shards 0/2 + 1/2 merged with `deva-bench merge` equal the unsharded run (deterministic policy)."""
import json
import subprocess

import pytest
from conftest import cli_env, deva_cmd

from deva_bench.runner.run import RunConfig, run_evaluation

pytestmark = pytest.mark.sim

MW = dict(suite="metaworld_mt50_state", policy="scripted", tasks="43,44", rollouts=2, seeds=(0,), max_steps=60)
FIELDS = ("key", "success", "steps", "error", "init_state")


def rows(run_dir):
    lines = (run_dir / "episodes.jsonl").read_text().splitlines()
    return [tuple(json.loads(x)[f] for f in FIELDS) for x in lines]


def merge(*args):
    return subprocess.run([*deva_cmd(), "merge", *map(str, args)], capture_output=True, text=True, timeout=120,
                          env=cli_env(), stdin=subprocess.DEVNULL)


def test_shards_merged_equal_unsharded(tmp_path):
    full = run_evaluation(RunConfig(**MW), out=tmp_path / "full", progress=False)
    s0 = run_evaluation(RunConfig(**MW, shard=(0, 2)), out=tmp_path / "s0", progress=False)
    s1 = run_evaluation(RunConfig(**MW, shard=(1, 2)), out=tmp_path / "s1", progress=False)
    assert len(rows(s0)) == len(rows(s1)) == 2
    p = merge(s1, s0, s1, "--out", tmp_path / "merged")  # s1 twice: de-duplicated by key
    assert p.returncode == 0, p.stderr[-2000:]
    merged = tmp_path / "merged"
    assert rows(merged) == rows(full)  # same keys, same outcomes, in the protocol's key order
    assert len({r[2] for r in rows(full)}) > 1  # outcomes differ per episode: a meaningful check
    man = json.loads((merged / "manifest.json").read_text())
    assert man["status"] == "complete" and man["config"]["shard"] is None and man["n_episodes"] == 4
    assert sorted(tuple(m["shard"]) for m in man["merged_from"]) == [(0, 2), (1, 2), (1, 2)]

    other = run_evaluation(RunConfig(**{**MW, "max_steps": 30}, shard=(0, 2)), out=tmp_path / "other", progress=False)
    bad = merge(s0, other, "--out", tmp_path / "bad")
    assert bad.returncode == 2 and "max_steps" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "bad").exists()

    from deva_bench.store.lock import RunLock

    with RunLock(s0):  # a run still being written (here: held by this process) is not merged
        busy = merge(s0, s1, "--out", tmp_path / "busy")
    assert busy.returncode == 2 and "is in use by another deva-bench run" in busy.stderr, busy.stderr
    assert len(busy.stderr.strip().splitlines()) == 1 and not (tmp_path / "busy").exists()
    (tmp_path / "taken").mkdir()
    with RunLock(tmp_path / "taken"):  # a second merge into the same --out
        taken = merge(s0, s1, "--out", tmp_path / "taken")
    assert taken.returncode == 2 and "being written by another" in taken.stderr, taken.stderr
    assert [p.name for p in (tmp_path / "taken").iterdir()] == ["run.lock"]
