"""One writer per run directory: an exclusive ``flock`` on ``<run_dir>/run.lock``.

The holder writes its pid, host and start time into the file, so a second ``run``/``--resume`` on
the same folder exits 2 naming who holds it. The kernel drops the lock when the holder exits, even
on SIGKILL, so a killed run never leaves a stale lock behind.
"""
from __future__ import annotations

import datetime as _dt
import fcntl
import os
import socket
from pathlib import Path

from deva_bench.errors import UsageError

LOCK_FILE = "run.lock"


class RunLock:
    """``with RunLock(run_dir):`` ... (or ``acquire()`` / ``release()``); never blocks."""

    def __init__(self, run_dir: str | os.PathLike):
        self.run_dir = Path(run_dir)
        self.path = self.run_dir / LOCK_FILE
        self._fd: int | None = None

    def acquire(self) -> "RunLock":
        """Take the lock or raise UsageError naming the process that holds it."""
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.read(fd, 512).decode(errors="replace").strip() or "a process that has not said who it is"
            os.close(fd)
            raise UsageError(f"{self.run_dir} is in use by another deva-bench run ({holder}); "
                             "wait for it to finish or stop it") from None
        os.ftruncate(fd, 0)
        stamp = _dt.datetime.now().isoformat(timespec="seconds")
        os.write(fd, f"pid {os.getpid()} on host {socket.gethostname()} since {stamp}\n".encode())
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.ftruncate(self._fd, 0)
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> "RunLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def lock_holder(run_dir: str | os.PathLike) -> str | None:
    """Who holds ``run_dir``'s lock now (its pid/host line), or None if no process does.

    Only reads: opens the lock file read-only and tries a shared lock, released at once."""
    path = Path(run_dir) / LOCK_FILE
    try:
        fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError:
        return os.read(fd, 512).decode(errors="replace").strip() or "a process that has not said who it is"
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)
