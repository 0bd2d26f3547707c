"""A whole run: resolve protocol and policy, expand episode keys, run what is not yet done,
append each result as it finishes, keep the manifest current.

Layout of a run directory::

    results/runs/<run-id>/manifest.json   resolved protocol, versions, git, assets, policy
    results/runs/<run-id>/episodes.jsonl  one JSON line per finished episode (append-only)
"""
from __future__ import annotations

import datetime as _dt
import os
import secrets
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

from deva_bench.errors import UsageError
from deva_bench.paths import runs_dir
from deva_bench.policy.chunking import ChunkExecutor
from deva_bench.policy.registry import make_policy
from deva_bench.protocol import SuiteProtocol, resolve_suites
from deva_bench.runner.executors import ExecConfig, Job, Sink, open_backend
from deva_bench.runner.schedule import Selection, episode_keys, parse_tasks, shard
from deva_bench.runner.specs import check_policy_against_suite
from deva_bench.store import EpisodeStore, read_episodes, read_manifest, write_manifest
from deva_bench.store.manifest import environment, git_commit, package_versions
from deva_bench.types import EpisodeKey, EpisodeResult


@dataclass(frozen=True)
class RunConfig:
    """Everything that defines a run. Stored in the manifest; ``--resume`` rebuilds it from there."""

    suite: str
    policy: str
    policy_args: dict[str, Any] = field(default_factory=dict)
    tasks: str | None = None          # "all" / None, or "0,3" / "0-4"
    rollouts: int | None = None
    seeds: tuple[int, ...] | None = None
    variants: tuple[str, ...] = ("",)
    max_steps: int | None = None
    shard: tuple[int, int] | None = None
    env_wrappers: tuple[str, ...] = ()  # "module:callable(env, protocol) -> env", applied in order
    command: str = "run"
    extra: dict[str, Any] = field(default_factory=dict)  # recorded as-is (e.g. perturbation setup)
    fast_render: bool = False  # no shadows/reflections/multisampling: changes images, so part of the config

    def to_dict(self) -> dict[str, Any]:
        return {"suite": self.suite, "policy": self.policy, "policy_args": redact(self.policy_args),
                "tasks": self.tasks, "rollouts": self.rollouts,
                "seeds": list(self.seeds) if self.seeds is not None else None,
                "variants": list(self.variants), "max_steps": self.max_steps,
                "shard": list(self.shard) if self.shard else None, "env_wrappers": list(self.env_wrappers),
                "command": self.command, "extra": self.extra, "fast_render": self.fast_render}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "RunConfig":
        args = {k: v for k, v in (d.get("policy_args") or {}).items() if v != "***"}  # secrets: from env on resume
        return cls(suite=d["suite"], policy=d["policy"], policy_args=args,
                   tasks=d.get("tasks"), rollouts=d.get("rollouts"),
                   seeds=tuple(d["seeds"]) if d.get("seeds") is not None else None,
                   variants=tuple(d.get("variants") or ("",)), max_steps=d.get("max_steps"),
                   shard=tuple(d["shard"]) if d.get("shard") else None,
                   env_wrappers=tuple(d.get("env_wrappers") or ()), command=d.get("command", "run"),
                   extra=d.get("extra") or {}, fast_render=bool(d.get("fast_render", False)))


@dataclass
class Plan:
    """A resolved run: protocols, the policy, the full key list of this shard."""

    config: RunConfig
    protocols: list[SuiteProtocol]
    keys: list[EpisodeKey]
    policy: Any
    policy_decl: Any
    policy_args: dict[str, Any]


def preflight(protocols: list[SuiteProtocol]) -> None:
    """Run each suite's ``preflight: "module:func(protocol)"`` check (assets present, simulator
    importable) before anything is written; skipped where the env runs in another interpreter."""
    from deva_bench.envs.subprocess.factory import sim_python_for
    from deva_bench.registry import load_ref

    for p in protocols:
        ref = p.options.get("preflight")
        if ref and sim_python_for(p) is None:
            load_ref(ref)(p)


def plan_run(cfg: RunConfig) -> Plan:
    """Validate everything (suite, tasks, policy, spec) before anything is written."""
    protocols = resolve_suites(cfg.suite)
    preflight(protocols)
    if cfg.rollouts is not None and cfg.rollouts < 1:
        raise UsageError("--rollouts must be >= 1")
    if cfg.max_steps is not None and cfg.max_steps < 1:
        raise UsageError("--max-steps must be >= 1")
    keys: list[EpisodeKey] = []
    for p in protocols:
        tasks = parse_tasks(cfg.tasks, p.n_tasks, p.name, names=p.tasks)
        if cfg.rollouts is not None and p.init_state == "episode":
            n_init = int(p.options.get("init_states_per_task", p.rollouts_per_task))
            if cfg.rollouts > n_init:
                raise UsageError(f"--rollouts {cfg.rollouts} exceeds the {n_init} init states per task of {p.name}")
        keys += episode_keys([p], Selection(tasks=tasks, rollouts=cfg.rollouts, seeds=cfg.seeds, variants=cfg.variants))
    if cfg.shard:
        keys = shard(keys, *cfg.shard)
    action_dims = {p.action_dim for p in protocols}
    policy, decl, args = make_policy(cfg.policy, cfg.policy_args, action_dim=protocols[0].action_dim,
                                     simulator=protocols[0].simulator)
    for p in protocols:
        check_policy_against_suite(policy.spec, p, cfg.policy)
    if len(action_dims) > 1:
        raise UsageError(f"suites of {cfg.suite!r} have different action sizes {sorted(action_dims)}")
    return Plan(cfg, protocols, keys, policy, decl, args)


SECRET_WORDS = ("key", "token", "secret", "password")


def redact(args: dict[str, Any]) -> dict[str, Any]:
    """Policy arguments for the manifest, with API keys and tokens replaced by '***'."""
    return {k: ("***" if any(w in k.lower() for w in SECRET_WORDS) and v else v) for k, v in args.items()}


def new_run_id(cfg: RunConfig) -> str:
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    return f"{cfg.suite}-{cfg.policy}-{stamp}-{secrets.token_hex(2)}"


def _assets_status(protocols: list[SuiteProtocol]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if any(p.simulator == "libero" for p in protocols):
        try:
            from deva_bench.envs.libero.assets import verified_status

            out["libero"] = verified_status().to_dict()
        except Exception as e:  # noqa: BLE001 - recorded; env creation will raise the real error
            out["libero"] = {"ok": False, "status": f"unavailable: {e}"}
    return out


def env_kwargs_for(plan: Plan, all_cameras: bool = False) -> dict[str, dict[str, Any]]:
    """Per suite: the kwargs the env is made with. ``max_steps`` if overridden; ``cameras`` = only
    those the policy declares (PolicySpec.cameras) where the env takes ``cameras=``, unless
    ``all_cameras`` (a recorder is on); the fast-render switch where asked (UsageError if the
    suite's env has none)."""
    import inspect

    from deva_bench.registry import load_ref

    out: dict[str, dict[str, Any]] = {}
    cams = tuple(plan.policy.spec.cameras)
    for p in plan.protocols:
        kw: dict[str, Any] = {"max_steps": plan.config.max_steps} if plan.config.max_steps else {}
        try:
            params = inspect.signature(load_ref(p.env_entry_point)).parameters
        except Exception:  # noqa: BLE001 - env creation will report the real problem
            params = {}
        if cams and not all_cameras and "cameras" in params:
            kw["cameras"] = cams
        if plan.config.fast_render:
            if "fast_render" in params:
                kw["fast_render"] = True
            elif "render_quality" in params:
                kw["render_quality"] = "fast"
            else:
                raise UsageError(f"--fast-render is not supported by suite {p.name!r}")
        out[p.name] = kw
    return out


def execution_record(plan: Plan, exe: ExecConfig, env_kwargs: dict) -> dict[str, Any]:
    """The manifest's ``execution`` section: backend, workers, resets, rendering."""
    resets = {}
    for p in plan.protocols:
        if p.simulator == "libero":
            hard = bool(p.options.get("hard_reset", True))
            resets[p.name] = ("hard (LIBERO hard_reset=True: the MuJoCo model is rebuilt each reset)" if hard
                              else "soft (hard_reset=False: the model is kept, state reset)")
        else:
            resets[p.name] = "env.reset() each episode (simulator default)"
    return {**exe.to_dict(),
            "env_reuse": "one env per task and worker, reused across its episodes; a fresh env after an error",
            "resets": resets, "env_kwargs": env_kwargs, "fast_render": plan.config.fast_render,
            "batching": "policy.act once per batch of ready observations" if exe.backend != "inprocess"
            else "one slot"}


def build_manifest(plan: Plan, run_id: str, run_dir: Path) -> dict[str, Any]:
    return {
        "run_id": run_id, "run_dir": str(run_dir), "created": _dt.datetime.now().isoformat(timespec="seconds"),
        "config": plan.config.to_dict(), "argv": sys.argv,
        "suites": [{**p.to_dict(), "content_hash": p.content_hash()} for p in plan.protocols],
        "policy": {"name": plan.config.policy, "declaration": plan.policy_decl.source,
                   "adapter": plan.policy_decl.adapter, "args": redact(plan.policy_args),
                   "execute_per_chunk": plan.policy_decl.execute, "identity": plan.policy.identity()},
        "selection": {"tasks": plan.config.tasks, "rollouts": plan.config.rollouts,
                      "seeds": list(plan.config.seeds) if plan.config.seeds else None,
                      "variants": list(plan.config.variants), "shard": plan.config.shard},
        "n_episodes": len(plan.keys), "versions": package_versions(), "git": git_commit(),
        "environment": environment(), "assets": _assets_status(plan.protocols),
        "execution": {},  # filled by run_evaluation (execution_record)
        "env_protocol": {}, "status": "running",
    }


def _resolve_run_dir(ref: str | os.PathLike) -> Path:
    p = Path(ref)
    if (p / "manifest.json").exists():
        return p
    q = runs_dir() / str(ref)
    if (q / "manifest.json").exists():
        return q
    raise UsageError(f"no run found at {ref} (looked in {p} and {q})")


def resolve_run_dir(ref: str | os.PathLike) -> Path:
    """A run directory from a path or a run id under results/runs."""
    return _resolve_run_dir(ref)


ProgressFactory = Callable[[int, int], Any]


def run_evaluation(cfg: RunConfig | None = None, *, out: str | os.PathLike | None = None,
                   resume: str | os.PathLike | None = None, retry_errors: bool = False,
                   progress: bool = True, recorder_factory: Callable[[Path], Any] | None = None,
                   execution: ExecConfig | None = None) -> Path:
    """Run (or resume) an evaluation; returns the run directory. Results are appended as each
    episode finishes, so a killed run loses at most the episode in flight. ``execution`` picks the
    backend (in-process by default; see runner/executors)."""
    exe = execution or ExecConfig()
    exe.validate()
    if recorder_factory is not None and exe.backend != "inprocess":
        raise UsageError(f"--record works with --backend inprocess only (not {exe.backend})")
    if resume is not None:
        run_dir = _resolve_run_dir(resume)
        old = read_manifest(run_dir)
        stored = RunConfig.from_dict(old["config"])
        plan = plan_run(stored)
        old_hashes = [s.get("content_hash") for s in old.get("suites", [])]
        new_hashes = [p.content_hash() for p in plan.protocols]
        if old_hashes != new_hashes:
            raise UsageError(f"cannot resume {run_dir}: the suite protocol changed since the run started")
        manifest = old
        manifest.setdefault("resumed", []).append(_dt.datetime.now().isoformat(timespec="seconds"))
    else:
        if cfg is None:
            raise UsageError("run_evaluation needs a RunConfig or resume=")
        plan = plan_run(cfg)
        run_id = Path(out).name if out else new_run_id(cfg)
        run_dir = Path(out) if out else runs_dir() / run_id
        if (run_dir / "manifest.json").exists():
            raise UsageError(f"{run_dir} already holds a run; use --resume {run_dir} or another --out")
        manifest = None
    env_kwargs = env_kwargs_for(plan, all_cameras=recorder_factory is not None)
    finished = {r.key.id: r for r in read_episodes(run_dir)} if run_dir.exists() else {}
    done = {k for k, r in finished.items() if not (retry_errors and r.error)}
    pending = [k for k in plan.keys if k.id not in done]
    job = Job(pending, {p.name: p for p in plan.protocols}, env_kwargs, plan.config.env_wrappers,
              ChunkExecutor(plan.policy, execute=plan.policy_decl.execute))
    try:
        backend = open_backend(exe, job)  # bad settings / unreachable cluster: raised before anything is written
    except BaseException:
        plan.policy.close()
        raise
    try:
        if manifest is None:
            run_dir.mkdir(parents=True, exist_ok=True)
            manifest = build_manifest(plan, run_id, run_dir)
        manifest["execution"] = execution_record(plan, exe, env_kwargs)
        manifest["status"] = "running"
        write_manifest(run_dir, manifest)
        _execute(plan, job, backend, run_dir, manifest, finished, done, progress, recorder_factory)
    finally:
        backend.close()
        plan.policy.close()
    complete = {r.key.id for r in read_episodes(run_dir)} >= {k.id for k in plan.keys}
    manifest["status"] = "complete" if complete else "incomplete"
    write_manifest(run_dir, manifest)
    return run_dir


def _execute(plan: Plan, job: Job, backend, run_dir: Path, manifest: dict, finished: dict, done: set,
             progress: bool, recorder_factory) -> None:
    """Run the job on the backend; each result is appended to the store as it arrives."""
    store = EpisodeStore(run_dir)
    results = [finished[k.id] for k in plan.keys if k.id in done]
    job.recorder = recorder_factory(run_dir) if recorder_factory else None
    bar = _progress(len(plan.keys), len(results), progress)

    def on_result(res: EpisodeResult) -> None:
        store.append(res)
        results.append(res)
        _advance(bar, results)

    def on_env_protocol(suite: str, record: dict) -> None:
        if not manifest["env_protocol"].get(suite):
            manifest["env_protocol"][suite] = record
            write_manifest(run_dir, manifest)

    try:
        backend.run(job, Sink(on_result, on_env_protocol))
    finally:
        store.close()
        if getattr(job.recorder, "close", None):  # recorders may finish files in the background
            job.recorder.close()
        if bar is not None:
            bar.close()

def _progress(total: int, initial: int, enabled: bool):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="ep", dynamic_ncols=True, file=sys.stderr,
                disable=None if sys.stderr.isatty() else False, mininterval=1.0)


def _advance(bar, results: list[EpisodeResult]) -> None:
    if bar is None:
        return
    from deva_bench.scoring.live import progress_text

    bar.set_postfix_str(progress_text(results), refresh=False)
    bar.update(1)


__all__ = ["RunConfig", "Plan", "plan_run", "run_evaluation", "resolve_run_dir", "replace"]
