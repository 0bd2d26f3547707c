"""``deva-bench bench --mode execution``: in ONE run, measure (a) a bare loop calling the simulator
directly (same cameras, resolution, seeds, init states, settle steps and actions), (b) the harness
in-process, (c) the harness's worker pool with N workers; report steps/s, episodes/s, median
episode time, the ratios b/a and c/b, and resident memory per worker (peak, and first → last
sample to show growth across resets)."""
from __future__ import annotations

import os
import statistics
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from deva_bench.bench.libero_raw import CAMERAS


class Sampler:
    """A background thread calling ``sample()`` every ``period`` s while the ``with`` block runs
    (once more on exit if ``SAMPLE_ON_EXIT``); the one sampling loop the benchmarks share."""

    SAMPLE_ON_EXIT = False

    def __init__(self, period: float):
        self.period = period
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def sample(self) -> None:
        raise NotImplementedError

    def _run(self) -> None:
        while True:
            stopping = self._stop.is_set()
            if stopping and not self.SAMPLE_ON_EXIT:
                return
            self.sample()
            if stopping:
                return
            self._stop.wait(self.period)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()


class MemorySampler(Sampler):
    """Samples RSS of this process and its children every ``period`` s (a background thread)."""

    def __init__(self, period: float = 0.5):
        import psutil

        super().__init__(period)
        self.me = psutil.Process()
        self.samples: dict[int, list[int]] = {}

    def sample(self) -> None:
        import psutil

        for p in [self.me, *self.me.children(recursive=True)]:
            try:
                self.samples.setdefault(p.pid, []).append(p.memory_info().rss)
            except psutil.Error:
                pass

    def report(self, pids: set[int] | None = None, min_mb: float = 200.0) -> list[dict[str, float]]:
        """Per process with a simulator in it (peak over ``min_mb``): peak, first and last MB."""
        out = []
        for pid, xs in self.samples.items():
            if (pids is None or pid in pids) and max(xs) / 2**20 >= min_mb:
                out.append({"pid": pid, "peak_mb": round(max(xs) / 2**20), "first_mb": round(xs[0] / 2**20),
                            "last_mb": round(xs[-1] / 2**20)})
        return out


def _bare_libero(proto, task: int, episodes: int, max_steps: int, seed: int) -> dict[str, Any]:
    """The official-style loop (``bench/libero_raw.py``) with zero actions, gripper open."""
    import numpy as np

    from deva_bench.bench.libero_raw import official_libero_loop

    action = np.zeros(proto.action_dim)
    action[-1] = -1.0
    t0 = time.perf_counter()
    m = official_libero_loop(proto, task, episodes, max_steps, seed, lambda i, obs: action)
    return {"wall_s": time.perf_counter() - t0, "steps": sum(m["steps"]),
            "episode_s": [e - s for s, e in zip(m["starts"], m["ends"])]}


def _harness(suite: str, task: int, episodes: int, max_steps: int, seed: int, backend: str, workers: int,
             out: Path) -> dict[str, Any]:
    from deva_bench.runner.executors import ExecConfig
    from deva_bench.runner.run import RunConfig, run_evaluation
    from deva_bench.store import read_episodes

    cfg = RunConfig(suite=suite, policy="zero", tasks=str(task), rollouts=episodes, seeds=(seed,), max_steps=max_steps)
    t0 = time.perf_counter()
    exe = ExecConfig(backend=backend, workers=workers, lazy_observations=False)  # renders every step, as (a)
    run = run_evaluation(cfg, out=out, progress=False, execution=exe)
    wall = time.perf_counter() - t0
    res = read_episodes(run)
    return {"wall_s": wall, "steps": sum(r.steps for r in res), "episode_s": [r.wall_time_s for r in res],
            "errors": sum(1 for r in res if r.error)}


def _summary(m: dict[str, Any], episodes: int) -> dict[str, Any]:
    return {"wall_s": round(m["wall_s"], 2), "steps": m["steps"], "steps_per_s": round(m["steps"] / m["wall_s"], 3),
            "episodes_per_s": round(episodes / m["wall_s"], 4),
            "median_episode_s": round(statistics.median(m["episode_s"]), 3) if m["episode_s"] else None,
            **({"errors": m["errors"]} if "errors" in m else {})}


def bench_execution(suite: str = "libero_spatial", task: int = 0, episodes: int = 4, max_steps: int = 20,
                    workers: int | None = None, seed: int = 0, n: int | None = None) -> dict[str, Any]:
    """Measure (a) bare loop, (b) harness in-process, (c) harness pool; ``n`` = episodes if given."""
    from deva_bench.protocol import load_suite
    from deva_bench.runner.executors.pool import default_workers

    episodes = int(n or episodes)
    workers = int(workers or default_workers())
    task, max_steps, seed = int(task), int(max_steps), int(seed)
    proto = load_suite(suite)
    if proto.simulator != "libero":
        from deva_bench.errors import UsageError

        raise UsageError(f"bench --mode execution: the bare loop is written for LIBERO suites, not {suite!r}")
    out: dict[str, Any] = {"suite": suite, "task": task, "episodes": episodes, "max_steps": max_steps,
                           "workers": workers, "cameras": list(CAMERAS), "resolution": list(proto.resolution),
                           "cpu_count": os.cpu_count()}
    with tempfile.TemporaryDirectory() as tmp:
        with MemorySampler() as mem_a:
            a = _bare_libero(proto, task, episodes, max_steps, seed)
        with MemorySampler() as mem_b:
            b = _harness(suite, task, episodes, max_steps, seed, "inprocess", 1, Path(tmp) / "b")
        with MemorySampler() as mem_c:
            c = _harness(suite, task, episodes, max_steps, seed, "pool", workers, Path(tmp) / "c")
    me = os.getpid()
    out["a_bare"] = {**_summary(a, episodes), "memory": mem_a.report({me})}
    out["b_inprocess"] = {**_summary(b, episodes), "memory": mem_b.report({me})}
    out["c_pool"] = {**_summary(c, episodes), "memory_per_worker": mem_c.report(set(mem_c.samples) - {me})}
    sa, sb, sc = (x["steps_per_s"] for x in (out["a_bare"], out["b_inprocess"], out["c_pool"]))
    out["ratio_b_over_a"] = round(sb / sa, 3)
    out["ratio_c_over_b"] = round(sc / sb, 3)
    out["target"] = {"b_over_a": ">= 0.95", "c_over_b": f">= {0.85 * workers:.2f} (0.85 x N)"}
    ma, mb = out["a_bare"]["median_episode_s"], out["b_inprocess"]["median_episode_s"]
    out["median_episode_ratio_a_over_b"] = round(ma / mb, 3) if ma and mb else None
    out["note"] = ("wall times include env creation; the harness skips settle-step renders (bit-identical "
                   "first observation) while the bare loop renders them, as openpi's script does")
    return out
