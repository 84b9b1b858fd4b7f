"""A lock on an evaluation directory, so that two runs never append to one ``episodes.csv``.

The lock is the file ``DIR/.lock``, created atomically (``O_CREAT | O_EXCL``) and holding JSON
``{"pid", "host", "started", "command"}`` of its holder. A second run finds it and stops with
:class:`RunLockedError` naming the holder. A lock left by a process that no longer exists on this
host (killed with ``kill -9``, a crash) is stale: it is removed, with a message, and taken. A
lock from another host is never presumed stale (the message says how to remove it by hand).
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import socket
import sys
from pathlib import Path
from types import TracebackType
from typing import Any

from evaluation.errors import RunLockedError, StorageError

__all__ = ["DirectoryLock", "LOCK_NAME"]

LOCK_NAME = ".lock"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


class DirectoryLock:
    """``with DirectoryLock(directory): ...`` holds ``directory/.lock`` for the block."""

    def __init__(self, directory: str | os.PathLike) -> None:
        self.path = Path(directory) / LOCK_NAME
        self._held = False

    def _holder(self) -> dict[str, Any]:
        try:
            holder = json.loads(self.path.read_text(encoding="utf-8"))
            return holder if isinstance(holder, dict) else {}
        except (OSError, ValueError):
            return {}

    def acquire(self) -> None:
        """Take the lock; raise :class:`RunLockedError` if a live process holds it."""
        record = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "started": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "command": " ".join(sys.argv)[:500],
        }
        for _ in range(3):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                holder = self._holder()
                pid, host = holder.get("pid"), holder.get("host")
                if isinstance(pid, int) and host == record["host"] and not _alive(pid):
                    print(f"ttd-gym: removing the stale lock {self.path} of process {pid}, which has ended", file=sys.stderr)
                    try:
                        self.path.unlink()
                    except FileNotFoundError:
                        pass
                    continue
                if not holder:  # being written right now, or unreadable
                    raise RunLockedError(f"{self.path.parent} is locked by {self.path} (holder unreadable); if no run is using it, delete that file")
                raise RunLockedError(
                    f"{self.path.parent} is in use by another run: process {pid} on {host}, started "
                    f"{holder.get('started')} ({holder.get('command', '')!s}); wait for it to finish, "
                    f"use another --out, or delete {self.path} if that process is gone"
                )
            except OSError as error:
                raise StorageError(f"cannot create the lock file {self.path}: {error.strerror or error}") from error
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                json.dump(record, f)
            self._held = True
            return
        raise RunLockedError(f"could not take the lock {self.path}: it keeps reappearing")

    def release(self) -> None:
        """Remove the lock file if this object holds it (idempotent)."""
        if self._held:
            self._held = False
            try:
                self.path.unlink()
            except OSError:
                pass

    def __enter__(self) -> DirectoryLock:
        self.acquire()
        return self

    def __exit__(self, kind: type[BaseException] | None, value: BaseException | None, tb: TracebackType | None) -> None:
        self.release()
