"""``--policy lerobot``: a LeRobot pretrained-policy folder, served by ``deva-bench serve`` in the
LeRobot venv on 127.0.0.1 and reached over the openpi protocol through :class:`RemotePolicy`.

The spec comes from the folder's ``config.json`` (:mod:`.features`), so ``run`` checks cameras,
image size, state and action sizes against the suite before the server is started. The server is
started at the first episode; if it cannot start (lerobot cannot load the folder, say), every
episode records that one-line error. ``close`` stops it; so does this process's death, however it
dies: the server runs with ``--exit-with-parent`` on a stdin pipe only this process holds.
"""
from __future__ import annotations

import json
import subprocess
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from deva_bench.errors import UsageError
from deva_bench.policy.base import EpisodeInfo, Policy
from deva_bench.policy.lerobot.features import read_features
from deva_bench.policy.lerobot.venv import lerobot_python, process_options
from deva_bench.policy.remote.errors import RemotePolicyError

SERVER_POLICY = "lerobot_local"   # policies/lerobot_local.yaml: what the server runs


def _address_line(proc: subprocess.Popen, log, timeout: float) -> str:
    """The server's ``deva-bench serve: policy ... on ws://...`` line, or '' if none came within
    ``timeout`` or stdout closed. lerobot prints to stdout too: a thread keeps draining it (into ``log``)
    for the server's whole life, so a full pipe never blocks the server."""
    found, box = threading.Event(), []

    def drain():
        for line in proc.stdout:
            if not found.is_set() and "ws://" in line and line.startswith("deva-bench serve:"):
                box.append(line)
                found.set()
            else:
                try:
                    log.write(line)
                    log.flush()
                except (ValueError, OSError):  # log closed: the policy is closing
                    pass
        found.set()

    threading.Thread(target=drain, daemon=True, name="lerobot-serve-stdout").start()
    found.wait(timeout)
    return box[0] if box else ""


class LeRobotPolicy(Policy):
    """A LeRobot policy folder (``path``) run by lerobot itself in ``python`` (default ``.venv-lerobot``).

    ``cameras``: ``{feature: suite camera}`` for image features not named ``observation.images.<camera>``;
    ``device``: torch device of the server (cpu); ``startup_timeout``: seconds for lerobot to load;
    ``timeout``: seconds per reply."""

    def __init__(self, path: str | None = None, python: str | None = None, device: str = "cpu",
                 cameras: Mapping[str, str] | None = None, startup_timeout: float = 300.0, timeout: float = 120.0):
        if not path:
            raise UsageError("policy 'lerobot' needs --policy-arg path=DIR (a folder saved by lerobot's save_pretrained)")
        self.features = read_features(path, cameras)
        self.path = str(Path(str(path)).expanduser().resolve())
        self.python = lerobot_python(python)
        self.device, self.cameras = str(device), dict(self.features.cameras)
        self.startup_timeout, self.timeout = float(startup_timeout), float(timeout)
        self.spec = self.features.spec()
        self._proc: subprocess.Popen | None = None
        self._log = None
        self._remote = None
        self._start_error: str | None = None

    # -- the server process -------------------------------------------------------------------
    def command(self) -> list[str]:
        """The server's command line (``deva-bench serve`` in the LeRobot venv, loopback, a free port)."""
        return [self.python, "-m", "deva_bench", "serve", "--policy", SERVER_POLICY,
                "--policy-arg", f"path={json.dumps(self.path)}", "--policy-arg", f"device={self.device}",
                "--policy-arg", f"cameras={json.dumps(self.cameras)}", "--host", "127.0.0.1", "--port", "0",
                "--exit-with-parent"]

    def _server(self):
        if self._remote is not None:
            return self._remote
        if self._start_error:
            raise RemotePolicyError(self._start_error)
        from deva_bench.policy.remote.client import RemotePolicy

        self._log = tempfile.TemporaryFile(mode="w+", prefix="deva-lerobot-serve-")
        t0 = time.perf_counter()
        self._proc = subprocess.Popen(self.command(), stdout=subprocess.PIPE, stderr=self._log, text=True,
                                      stdin=subprocess.PIPE, **process_options())
        line = _address_line(self._proc, self._log, self.startup_timeout)
        if "ws://" not in line:
            if line == "" and self._proc.poll() is None:
                try:  # stdout closed: the process is exiting
                    self._proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    pass
            self._start_error = f"lerobot server for {self.path} did not start ({self._why(line)})"
            self._stop()
            raise RemotePolicyError(self._start_error)
        self.startup_s = time.perf_counter() - t0
        url = line.split("ws://", 1)[1].split()[0]
        self._remote = RemotePolicy(url=f"ws://{url}", action_dim=self.spec.action_dim, retries=0, timeout=self.timeout)
        return self._remote

    def _why(self, line: str) -> str:
        rc = self._proc.poll() if self._proc else None
        tail = ""
        if self._log is not None:
            self._log.seek(0)
            lines = [s.strip() for s in self._log.read().splitlines() if s.strip()]
            tail = lines[-1] if lines else ""
        if rc is None:
            return f"no address within {self.startup_timeout:g} s" + (f"; last stderr line: {tail}" if tail else "")
        return f"exited with code {rc}" + (f": {tail}" if tail else (f": {line.strip()}" if line.strip() else ""))

    def _stop(self) -> None:
        proc, self._proc = self._proc, None
        if proc is not None:
            try:
                proc.stdin.close()
            except OSError:
                pass
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()

    # -- Policy API ---------------------------------------------------------------------------
    def reset(self, slot: int, episode: EpisodeInfo) -> None:
        self._server().reset(slot, episode)

    def act(self, slots: Sequence[int], observations: Sequence[Mapping[str, Any]]) -> list[np.ndarray]:
        return self._server().act(slots, observations)

    def identity(self) -> dict[str, Any]:
        ident = {**super().identity(), "path": self.path, "policy_type": self.features.policy_type,
                 "cameras": self.cameras, "python": self.python, "device": self.device}
        if self._remote is not None:
            ident["server"] = self._remote.identity().get("server", {})
        return ident

    def close(self) -> None:
        if self._remote is not None:
            self._remote.close()
            self._remote = None
        self._stop()
        if self._log is not None:
            self._log.close()
            self._log = None
