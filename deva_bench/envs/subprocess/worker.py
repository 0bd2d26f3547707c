"""The simulator worker: ``python -m deva_bench.envs.subprocess.worker``, run by
:class:`~deva_bench.envs.subprocess.client.SubprocessEnv` under the suite's interpreter.

Reads requests from stdin and writes replies to the original stdout (frames of
:mod:`~deva_bench.envs.subprocess.wire`); anything the simulator prints goes to stderr instead.
Needs only numpy, pyyaml, gymnasium and the simulator stack; deva_bench comes from PYTHONPATH.
Requests: ``make {suite, task, kwargs}``, ``reset {seed, options}``, ``step {action, render}``,
``render``, ``ping``, ``close``.
"""
from __future__ import annotations

import os
import platform
import sys
import traceback
from typing import Any


def _versions() -> dict[str, Any]:
    from importlib import metadata

    out = {"python": platform.python_version(), "executable": sys.executable}
    for name in ("numpy", "gymnasium", "mujoco", "robosuite", "metaworld", "robocasa"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


class Worker:
    """Holds at most one env; answers one request at a time."""

    def __init__(self):
        self.env = None

    def handle(self, req: dict[str, Any]) -> dict[str, Any]:
        cmd = req.get("cmd")
        if cmd == "ping":
            return {"ok": True, "versions": _versions()}
        if cmd == "make":
            return self._make(req)
        if self.env is None and cmd != "close":
            raise RuntimeError(f"{cmd!r} before 'make'")
        if cmd == "reset":
            obs, info = self.env.reset(seed=req.get("seed"), options=req.get("options"))
            return {"ok": True, "obs": obs, "info": info}
        if cmd == "step":
            self.env.render_next = bool(req.get("render", True))
            obs, reward, terminated, truncated, info = self.env.step(req["action"])
            return {"ok": True, "obs": obs, "reward": float(reward), "terminated": bool(terminated),
                    "truncated": bool(truncated), "info": info}
        if cmd == "render":
            return {"ok": True, "image": self.env.render()}
        if cmd == "close":
            if self.env is not None:
                self.env.close()
                self.env = None
            return {"ok": True}
        raise ValueError(f"unknown command {cmd!r}: valid make, reset, step, render, ping, close")

    def _make(self, req: dict[str, Any]) -> dict[str, Any]:
        from deva_bench.envs.base import suite_env_class
        from deva_bench.envs.subprocess.spaces import describe
        from deva_bench.protocol import load_suite

        proto = load_suite(req["suite"])
        cls = suite_env_class(proto)
        self.env = cls(suite=proto.name, task=int(req.get("task", 0)), **(req.get("kwargs") or {}))
        return {"ok": True, "observation_space": describe(self.env.observation_space),
                "action_space": describe(self.env.action_space), "protocol_record": self.env.protocol_record(),
                "versions": _versions()}


def serve(in_fd: int, out_fd: int) -> int:
    """Answer requests until ``close`` or end of input."""
    from deva_bench.envs.subprocess.wire import WireError, read_message, write_message
    from deva_bench.errors import UsageError

    worker = Worker()
    while True:
        try:
            req = read_message(in_fd)
        except WireError:
            break
        try:
            reply = worker.handle(req if isinstance(req, dict) else {})
        except Exception as e:  # noqa: BLE001 - reported to the runner, which decides
            tb = traceback.extract_tb(e.__traceback__)
            where = f" at {tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno}" if tb else ""
            reply = {"ok": False, "kind": "usage" if isinstance(e, UsageError) else "error",
                     "error": f"{e}" if isinstance(e, UsageError) else f"{type(e).__name__}: {e}{where}"}
        try:
            write_message(out_fd, reply)
        except OSError:  # BrokenPipe: the runner is gone (killed); stop without a traceback
            break
        if req.get("cmd") == "close" if isinstance(req, dict) else False:
            break
    if worker.env is not None:
        worker.env.close()
    return 0


def main() -> int:
    out_fd = os.dup(1)   # the protocol stream
    os.dup2(2, 1)        # stray prints of the simulator go to stderr, not into the frames
    sys.stdout = sys.stderr
    return serve(0, out_fd)


if __name__ == "__main__":
    sys.exit(main())
