"""Evaluation in the training loop: every ``--eval-every`` steps a snapshot of the weights is
evaluated by ``deva-bench run SUITE --policy deva`` in the background (:func:`launch_eval`);
:func:`check_eval` validates the options before anything is written, :func:`wait_evals` collects
the exit statuses."""
from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING

from deva_bench.errors import UsageError
from deva_bench.store.aside import move_aside

if TYPE_CHECKING:
    from deva_bench.models.deva.model import DevaModel


def eval_command(suite: str, checkpoint: Path, run_out: Path, args=None) -> list[str]:
    """The ``deva-bench run`` command line that evaluates ``checkpoint`` on ``suite`` into ``run_out``."""
    return [sys.executable, "-m", "deva_bench", "run", suite, "--policy", "deva", "--policy-arg",
            f"checkpoint={checkpoint}", "--out", str(run_out), "--no-progress", *(args or [])]


def check_eval(suite: str | None, every: int | None, args=None) -> None:
    """UsageError unless the evaluation options make a valid ``deva-bench run`` (before anything is written)."""
    if not every and not suite and not args:
        return
    if not every or every < 1 or not suite:
        raise UsageError("periodic evaluation needs both --eval-every N (N >= 1) and --eval SUITE")
    from deva_bench.commands.parser import build_parser
    from deva_bench.protocol import resolve_suites

    resolve_suites(suite)       # an unknown suite is a UsageError naming the valid ones
    bad = [a for a in (args or []) if a.split("=", 1)[0] in ("--policy", "--out", "--resume")
           or a.startswith("--policy-arg=checkpoint=")]
    if bad:
        raise UsageError(f"--eval-arg {bad[0]}: the training sets the policy, its checkpoint and --out itself")
    import contextlib
    import io

    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            build_parser().parse_args(eval_command(suite, Path("x"), Path("y"), args)[3:])
    except SystemExit:
        raise UsageError(f"--eval-arg {' '.join(args or [])}: not valid for deva-bench run "
                         f"({err.getvalue().strip().splitlines()[-1] if err.getvalue().strip() else 'bad arguments'})"
                         ) from None


def saved_eval(out: Path) -> dict | None:
    """The evaluation options kept in the resume state of ``out`` (``suite``, ``every``, ``args``);
    None when there is none to read (no state, or one written before they were kept)."""
    import json

    try:
        doc = json.loads((out / "train_state.json").read_text())
        return (doc["meta"].get("progress") or {}).get("eval")
    except (OSError, ValueError, KeyError, AttributeError, TypeError):
        return None


def resumed_eval(out: Path, suite: str | None, every: int | None, args=None):
    """(suite, every, args) of the training resumed from ``out``: the run's own (:func:`saved_eval`);
    one given again must be the same (a UsageError naming the run's otherwise)."""
    saved = saved_eval(out)
    if saved is None:
        return suite, every, args
    given = {"suite": suite, "every": every, "args": args}
    flags = {"suite": "--eval", "every": "--eval-every", "args": "--eval-arg"}
    for key, value in given.items():
        if value is not None and value != saved.get(key):
            run = (f"evaluates {saved['suite']} every {saved['every']} steps with --eval-arg {saved.get('args') or []}"
                   if saved.get("suite") else "runs no evaluation")
            raise UsageError(f"{flags[key]} {value if key != 'args' else ' '.join(value)}: the training in {out} "
                             f"{run}; drop the evaluation options to resume it with its own")
    return saved.get("suite"), saved.get("every"), saved.get("args")


def launch_eval(out: Path, step: int, model: DevaModel, state: dict, stats: dict, meta: dict, suite: str,
                args=None):
    """Snapshot ``state`` as checkpoint ``out/eval/step-<step>`` and start ``deva-bench run`` on it in
    the background (its output in ``run.log`` beside it); returns (record, process)."""
    import subprocess

    from deva_bench.models.deva.checkpoint import save_checkpoint

    snap = out / "eval" / f"step-{step + 1}"
    aside = move_aside(snap, "lost")
    save_checkpoint(snap, model, stats, {**meta, "eval_of": str(out), "eval_step": step + 1}, state=state)
    run_out = snap / "run"
    with open(snap / "run.log", "w") as log:
        proc = subprocess.Popen(eval_command(suite, snap.resolve(), run_out.resolve(), args), stdout=log,
                                stderr=subprocess.STDOUT, cwd=Path.cwd())
    rec = {"step": step + 1, "checkpoint": str(snap), "run": str(run_out), "suite": suite}
    return ({**rec, "moved_aside": str(aside)} if aside else rec), proc


def wait_evals(procs) -> None:
    """Wait for the background evaluations; each record gets its exit status."""
    for rec, proc in procs:
        rec["returncode"] = proc.wait()
    procs.clear()
