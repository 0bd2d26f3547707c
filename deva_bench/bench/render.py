"""``deva-bench bench libero_spatial --mode render``: what lazy rendering (issue 14) buys, measured
through the product. In ONE run, with the variants' order alternating between repeats, it times:

- ``a_raw`` / ``a_raw1``: an official-style loop (hf-libero ``OffScreenRenderEnv`` made as the
  openpi / OpenVLA scripts make it, both cameras rendered every step, 10 settle steps, the chunked
  policy queried every 5 / every step) -- the baselines the targets are ratios to: each deva-bench
  variant is compared with the raw loop that executes the SAME actions (``c1`` with ``a_raw1``, the
  execute-5 variants with ``a_raw``), so physics and contacts are the same work on both sides;
- ``b_every``: deva-bench (``run_evaluation``, in-process) rendering every step (execute 5);
- ``c1`` / ``c5`` / ``c8``: deva-bench with lazy rendering (``ExecConfig(lazy_observations=True)``)
  at execute 1, 5 and 8;
- ``pool1`` / ``pool2``: the pool backend with 1 and 2 workers, lazy, execute 5.

Every variant gets the same actions: a seeded random chunked policy (``ChunkedRandomPolicy``, its
stream drawn from the episode key). Throughput per run is ``(n - W) / (t_n - t_W)``: completions
after each worker's first episode (which includes env creation), so env creation and worker start
are left out of every variant alike; ms/step is that span over the steps it covers. Medians over the
repeats. RSS: the process (or, for the pool, the workers) after the first and the last of
``rss_episodes`` short lazy episodes.

``bench_render_threads`` (``--mode render-threads``): LIBERO step time (every step rendered) with
``LP_NUM_THREADS`` = 1, 2 and unset, for 1 and 2 concurrent processes (llvmpipe's threads per
process; see runner/executors/worker_env.py for the default pool workers get).
"""
from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from deva_bench.bench.execution import Sampler
from deva_bench.bench.libero_raw import CAMERAS
from deva_bench.policy.base import EpisodeInfo, Policy, PolicySpec

EXECUTES = (1, 5, 8)
POLICY_NAME = "bench_chunked_e{}"


class ChunkedRandomPolicy(Policy):
    """Uniform random chunks of ``chunk`` actions in [-scale, scale], the stream seeded from the
    episode key (the same on every backend and in the raw loop). Reads no image."""

    def __init__(self, action_dim: int = 7, chunk: int = 8, scale: float = 0.5):
        self.spec = PolicySpec(action_dim=int(action_dim), chunk_length=int(chunk))
        self.chunk, self.scale = int(chunk), float(scale)
        self._rngs: dict[int, np.random.Generator] = {}

    def reset(self, slot: int, episode: EpisodeInfo) -> None:
        from deva_bench.policy.baselines import episode_seed

        self._rngs[slot] = np.random.default_rng(episode_seed(episode, "bench-chunked"))

    def act(self, slots: Sequence[int], observations: Sequence[Mapping[str, Any]]) -> list[np.ndarray]:
        return [self._rngs.setdefault(s, np.random.default_rng(0)).uniform(
            -self.scale, self.scale, (self.chunk, self.spec.action_dim)).astype(np.float32) for s in slots]


def write_policies(folder: Path, chunk: int, scale: float) -> None:
    """One declaration per execute value (``bench_chunked_e1`` ...), for ``$DEVA_EXTRA_POLICIES``."""
    for k in EXECUTES:
        (folder / f"{POLICY_NAME.format(k)}.yaml").write_text(
            f"name: {POLICY_NAME.format(k)}\nadapter: \"deva_bench.bench.render:ChunkedRandomPolicy\"\n"
            f"takes_action_dim: true\nargs:\n  chunk: {int(chunk)}\n  scale: {float(scale)}\n"
            f"chunk:\n  execute: {k}\n")


def rss_bytes(pids: Sequence[int] | None = None) -> int:
    """Resident memory of this process (``pids`` None) or of the given processes, summed."""
    import psutil

    total = 0
    for p in ([psutil.Process()] if pids is None else [psutil.Process(x) for x in pids]):
        try:
            total += p.memory_info().rss
        except psutil.Error:
            pass
    return total


class CompletionClock(Sampler):
    """Timestamps each line appended to ``episodes.jsonl`` (a background thread polling its size),
    with the RSS at that moment of this process or (``children``: pool workers) of its children."""

    SAMPLE_ON_EXIT = True  # a line written just before the block ends still gets its timestamp

    def __init__(self, path: Path, children: bool = False, period: float = 0.005):
        super().__init__(period)
        self.path, self.children = Path(path), children
        self.times: list[float] = []
        self.rss: list[int] = []
        self._size = -1

    def _lines(self) -> int:
        try:
            with open(self.path, "rb") as f:
                return f.read().count(b"\n")
        except OSError:
            return 0

    def sample(self) -> None:
        import psutil

        try:
            s = self.path.stat().st_size
        except OSError:
            s = -1
        if s == self._size:
            return
        self._size = s
        n = self._lines()
        if n > len(self.times):
            now = time.perf_counter()
            mem = rss_bytes([c.pid for c in psutil.Process().children()] if self.children else None)
            self.times += [now] * (n - len(self.times))
            self.rss += [mem] * (n - len(self.rss))


def _throughput(times: Sequence[float], steps: Sequence[int], warmup: int) -> dict[str, Any]:
    """Episodes/s and ms/step over the completions after the first ``warmup`` ones."""
    if len(times) <= warmup or warmup < 1:
        return {"episodes_per_s": None, "ms_per_step": None}
    span = times[-1] - times[warmup - 1]
    n_steps = sum(steps[warmup:])
    return {"episodes_per_s": (len(times) - warmup) / span if span > 0 else None,
            "ms_per_step": 1000.0 * span / n_steps if n_steps else None}


def raw_loop(proto, task: int, episodes: int, max_steps: int, seed: int, execute: int, chunk: int,
             scale: float) -> dict[str, Any]:
    """The official-style loop (``bench/libero_raw.py``) with the bench's chunked policy queried every
    ``execute`` steps; completion times and RSS per episode, like ``harness``."""
    from deva_bench.bench.libero_raw import official_libero_loop
    from deva_bench.envs.libero.loader import instruction_from_task_name
    from deva_bench.policy.chunking import ChunkExecutor
    from deva_bench.runner.episode import episode_info
    from deva_bench.types import EpisodeKey

    ex = ChunkExecutor(ChunkedRandomPolicy(proto.action_dim, chunk, scale), execute=execute)
    instruction = instruction_from_task_name(proto.tasks[task])

    def start(i: int) -> None:
        ex.reset(0, episode_info(proto, EpisodeKey(proto.name, task, seed, i), instruction))

    m = official_libero_loop(proto, task, episodes, max_steps, seed, lambda i, obs: ex.next_actions([0], [obs])[0],
                             on_episode_start=start, after_episode=rss_bytes)
    return {"times": m["ends"], "steps": m["steps"], "rss": m["after"], "errors": 0}


def harness(suite: str, task: int, episodes: int, max_steps: int, seed: int, execute: int, lazy: bool,
            backend: str, workers: int, out: Path) -> dict[str, Any]:
    """One ``run_evaluation`` (the product's runner, episode loop and backend) with the bench policy."""
    from deva_bench.runner.executors import ExecConfig
    from deva_bench.runner.run import RunConfig, run_evaluation
    from deva_bench.store import read_episodes

    cfg = RunConfig(suite=suite, policy=POLICY_NAME.format(execute), tasks=str(task), rollouts=episodes,
                    seeds=(seed,), max_steps=max_steps)
    exe = ExecConfig(backend=backend, workers=workers, lazy_observations=lazy)
    with CompletionClock(out / "episodes.jsonl", children=backend != "inprocess") as clock:
        run_evaluation(cfg, out=out, progress=False, execution=exe)
    res = read_episodes(out)  # in completion order, as the clock saw them
    return {"times": clock.times, "steps": [r.steps for r in res], "rss": clock.rss,
            "errors": sum(1 for r in res if r.error), "first_error": next((r.error for r in res if r.error), None)}


VARIANTS = {  # name: (execute, lazy, backend, workers); None = the raw loop
    "a_raw": None,
    "a_raw1": None,
    "b_every": (5, False, "inprocess", 1),
    "c1": (1, True, "inprocess", 1),
    "c5": (5, True, "inprocess", 1),
    "c8": (8, True, "inprocess", 1),
    "pool1": (5, True, "pool", 1),
    "pool2": (5, True, "pool", 2),
}


RAW_EXECUTE = {"a_raw": 5, "a_raw1": 1}  # the raw loops' execute (the actions they run)


def rss_flatness(mb: Sequence[float]) -> dict[str, Any]:
    """Does memory keep growing? The first and second half of the episodes' RSS samples compared by
    median and by peak (a hard reset frees and re-allocates the model, so single samples swing by
    hundreds of MB; a leak shows as a second half above the first)."""
    xs = [float(x) for x in mb]
    if len(xs) < 4:
        return {"halves_median_mb": None, "halves_peak_mb": None}
    h = len(xs) // 2
    first, second = xs[:h], xs[h:]
    return {"halves_median_mb": [round(statistics.median(first)), round(statistics.median(second))],
            "halves_peak_mb": [round(max(first)), round(max(second))]}


def _median(xs):
    xs = [x for x in xs if x is not None]
    return statistics.median(xs) if xs else None


def _ratio(a, b):
    return round(a / b, 3) if a and b else None


def bench_render(suite: str = "libero_spatial", task: int = 0, episodes: int = 3, repeats: int = 2,
                 max_steps: int = 40, chunk: int = 8, scale: float = 0.5, seed: int = 0, rss_episodes: int = 40,
                 rss_max_steps: int = 10, variants: str = "all", n: int | None = None) -> dict[str, Any]:
    """Throughput of the variants above (``episodes`` per worker and run, ``repeats`` runs each,
    alternating order), their ratios, and RSS over ``rss_episodes`` lazy episodes (0: skip)."""
    from deva_bench.errors import UsageError
    from deva_bench.protocol import load_suite

    episodes, repeats, max_steps = int(n or episodes), int(repeats), int(max_steps)
    task, seed, chunk, scale = int(task), int(seed), int(chunk), float(scale)
    rss_episodes, rss_max_steps = int(rss_episodes), int(rss_max_steps)
    names = list(VARIANTS) if variants == "all" else [v.strip() for v in str(variants).split(",") if v.strip()]
    unknown = sorted(set(names) - set(VARIANTS))
    if unknown:
        raise UsageError(f"bench --mode render: unknown variant {unknown[0]!r}: valid {', '.join(VARIANTS)}")
    if min(episodes, repeats, max_steps, chunk) < 1 or rss_episodes < 0 or rss_max_steps < 1:
        raise UsageError("bench --mode render: episodes, repeats, max_steps, chunk, rss_max_steps must be >= 1")
    proto = load_suite(suite)
    if proto.simulator != "libero":
        raise UsageError(f"bench --mode render: the raw loop is written for LIBERO suites, not {suite!r}")
    if not 0 <= task < len(proto.tasks):
        raise UsageError(f"bench --mode render: task {task} not in 0..{len(proto.tasks) - 1}")
    os.environ.setdefault("MUJOCO_GL", "egl")
    runs: dict[str, list[dict[str, Any]]] = {v: [] for v in names}
    order_log = []
    saved = os.environ.get("DEVA_EXTRA_POLICIES")
    with tempfile.TemporaryDirectory(prefix="deva-bench-render-") as tmp:
        pol = Path(tmp) / "policies"
        pol.mkdir()
        write_policies(pol, chunk, scale)
        os.environ["DEVA_EXTRA_POLICIES"] = os.pathsep.join([p for p in (saved, str(pol)) if p])
        try:
            for r in range(repeats):
                order = names if r % 2 == 0 else names[::-1]
                order_log.append(order)
                for v in order:
                    spec = VARIANTS[v]
                    load0 = os.getloadavg()[0]
                    if spec is None:
                        m = raw_loop(proto, task, episodes, max_steps, seed, RAW_EXECUTE[v], chunk, scale)
                        warm = 1
                    else:
                        ex, lazy, backend, workers = spec
                        m = harness(suite, task, episodes * workers, max_steps, seed, ex, lazy, backend, workers,
                                    Path(tmp) / f"{v}-{r}")
                        warm = workers
                    runs[v].append({**m, **_throughput(m["times"], m["steps"], warm),
                                    "load_1min": [round(load0, 2), round(os.getloadavg()[0], 2)]})
            rss = None
            if rss_episodes:
                m = harness(suite, task, rss_episodes, rss_max_steps, seed, 5, True, "inprocess", 1, Path(tmp) / "rss")
                mb = [x / 2**20 for x in m["rss"]]
                rss = {"episodes": len(mb), "max_steps": rss_max_steps, "first_mb": round(mb[0]) if mb else None,
                       "last_mb": round(mb[-1]) if mb else None, "max_mb": round(max(mb)) if mb else None,
                       "growth_mb": round(mb[-1] - mb[0]) if mb else None, "errors": m["errors"],
                       **rss_flatness(mb), "curve_mb": [round(x) for x in mb]}
        finally:
            if saved is None:
                os.environ.pop("DEVA_EXTRA_POLICIES", None)
            else:
                os.environ["DEVA_EXTRA_POLICIES"] = saved
    return _report(suite, task, episodes, repeats, max_steps, chunk, scale, runs, order_log, rss, proto)


def _report(suite, task, episodes, repeats, max_steps, chunk, scale, runs, order_log, rss, proto) -> dict[str, Any]:
    rows = {}
    for v, ms in runs.items():
        rows[v] = {"episodes_per_s": _round(_median([m["episodes_per_s"] for m in ms]), 4),
                   "ms_per_step": _round(_median([m["ms_per_step"] for m in ms]), 1),
                   "per_repeat_episodes_per_s": [_round(m["episodes_per_s"], 4) for m in ms],
                   "load_1min_start_end": [m.get("load_1min") for m in ms],
                   "errors": sum(m["errors"] for m in ms)}
        first = next((m.get("first_error") for m in ms if m.get("first_error")), None)
        if first:
            rows[v]["first_error"] = first
    eps = {v: r["episodes_per_s"] for v, r in rows.items()}
    ratios = {"c5_over_a": _ratio(eps.get("c5"), eps.get("a_raw")),
              "c1_over_a": _ratio(eps.get("c1"), eps.get("a_raw1")),
              "c8_over_a": _ratio(eps.get("c8"), eps.get("a_raw")),
              "b_over_a": _ratio(eps.get("b_every"), eps.get("a_raw")),
              "pool2_over_pool1": _ratio(eps.get("pool2"), eps.get("pool1"))}
    table = [f"{'variant':<10} {'episodes/s':>11} {'ms/step':>8}"]
    for v, r in rows.items():
        table.append(f"{v:<10} {_fmt(r['episodes_per_s'], 4):>11} {_fmt(r['ms_per_step'], 1):>8}")
    table += [f"{k} = {_fmt(x, 3)}" for k, x in ratios.items() if x is not None]
    if rss:
        table.append(f"RSS over {rss['episodes']} lazy episodes: first {rss['first_mb']} MB, last {rss['last_mb']} MB; "
                     f"median first/second half {rss['halves_median_mb']} MB, peak {rss['halves_peak_mb']} MB")
    return {"suite": suite, "task": task, "episodes_per_worker_and_run": episodes, "repeats": repeats,
            "max_steps": max_steps, "settle_steps": proto.settle_steps, "cameras": list(CAMERAS),
            "resolution": list(proto.resolution), "policy": f"ChunkedRandomPolicy(chunk={chunk}, scale={scale})",
            "cpu_count": os.cpu_count(), "lp_num_threads": os.environ.get("LP_NUM_THREADS"),
            "order": order_log, "variants": rows, "ratios": ratios,
            "targets": {"c5_over_a": ">= 3.0", "c1_over_a": ">= 1.0", "pool2_over_pool1": ">= 1.6",
                        "rss": "flat over 40 episodes"},
            "rss": rss, "table": table,
            "method": "episodes/s = (n - W) / (t_n - t_W) over completions after each worker's first episode "
                      "(env creation excluded alike); ms/step = that span / its steps; medians over repeats"}


def _round(x, nd):
    return None if x is None else round(x, nd)


def _fmt(x, nd):
    return "-" if x is None else f"{x:.{nd}f}"


# -- LP_NUM_THREADS ------------------------------------------------------------------------------
def lp_probe(suite: str, task: int, steps: int, seed: int) -> dict[str, Any]:
    """In a fresh process: make a LiberoEnv, reset, then ``steps`` rendered steps; median step ms."""
    from deva_bench.envs.libero.env import LiberoEnv

    env = LiberoEnv(suite, task)
    try:
        env.reset(seed=seed, options={"init_state": 0})
        rng = np.random.default_rng(seed)
        dts = []
        for _ in range(steps):
            a = rng.uniform(-0.5, 0.5, 7)
            t0 = time.perf_counter()
            env.step(a)
            dts.append(time.perf_counter() - t0)
    finally:
        env.close()
    return {"median_step_ms": 1000 * statistics.median(dts), "pid": os.getpid()}


def bench_render_threads(suite: str = "libero_spatial", task: int = 0, steps: int = 30, seed: int = 0,
                         threads: str = "1,2,unset", processes: str = "1,2", repeats: int = 2,
                         n: int | None = None) -> dict[str, Any]:
    """Median LIBERO step time (both cameras rendered) with LP_NUM_THREADS = each of ``threads``
    ("unset": llvmpipe's own default, one thread per core; "0": render in the calling thread) in
    each of ``processes`` concurrent fresh processes; the settings' order alternates between
    ``repeats``; medians over them."""
    steps, repeats = int(n or steps), int(repeats)
    settings = [t.strip() for t in str(threads).split(",") if t.strip()]
    counts = [int(p) for p in str(processes).split(",") if p.strip()]
    code = ("import json,sys; from deva_bench.bench.render import lp_probe; "
            "print(json.dumps(lp_probe(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]))))")
    configs = [(k, t) for k in counts for t in settings]
    got: dict[tuple[int, str], list[list[float]]] = {c: [] for c in configs}
    for r in range(repeats):
        for k, t in (configs if r % 2 == 0 else configs[::-1]):
            env = {key: v for key, v in os.environ.items() if key != "LP_NUM_THREADS"}
            env.setdefault("MUJOCO_GL", "egl")
            if t != "unset":
                env["LP_NUM_THREADS"] = t
            procs = [subprocess.Popen([sys.executable, "-c", code, suite, str(task), str(steps), str(seed + i)],
                                      env=env, stdout=subprocess.PIPE, text=True) for i in range(k)]
            got[(k, t)].append([json.loads(p.communicate()[0].strip().splitlines()[-1])["median_step_ms"]
                                for p in procs])
    out = []
    for (k, t), runs in got.items():
        ms = statistics.median(x for run in runs for x in run)
        total = statistics.median(sum(1000.0 / x for x in run) for run in runs)
        out.append({"processes": k, "LP_NUM_THREADS": t, "median_step_ms": round(ms, 1),
                    "steps_per_s_all": round(total, 2), "per_repeat_ms": [[round(x, 1) for x in run] for run in runs]})
    return {"suite": suite, "task": task, "steps": steps, "repeats": repeats, "cpu_count": os.cpu_count(),
            "rows": out,
            "table": [f"{r['processes']} proc, LP_NUM_THREADS={r['LP_NUM_THREADS']:<5}: "
                      f"{r['median_step_ms']:.1f} ms/step, {r['steps_per_s_all']:.2f} steps/s total" for r in out]}
