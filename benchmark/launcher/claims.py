"""Who is running a run right now: a claim file per run, so that concurrent workers never run the
same seed twice (``tma bench worker`` replicas under docker compose, two launchers on one dir).

A claim is ``claim.json`` in the run's directory, created under a file lock, holding the owner's host, pid
and a token; its owner touches it every ``HEARTBEAT_S`` while the student runs. A claim is stale,
and may be taken over, when its owner's process is gone (same host; or the pid is ours but the
claim is not, as after a container restart), or it has not been touched for ``STALE_S`` (any host:
a container that died).
"""

from __future__ import annotations

import fcntl
import json
import os
import platform
import threading
import time
import uuid
from pathlib import Path

CLAIM = "claim.json"
HEARTBEAT_S = 10.0
STALE_S = 60.0
_live_tokens: set[str] = set()  # the claims this process holds now


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _stale(path: Path) -> bool:
    try:
        owner = json.loads(path.read_text())
        age = time.time() - path.stat().st_mtime
    except (OSError, json.JSONDecodeError):
        return True  # vanished or half-written by a dead owner
    if owner.get("host") == platform.node():
        pid = int(owner.get("pid", 0))
        if not _pid_alive(pid):
            return True
        if pid == os.getpid() and owner.get("token") not in _live_tokens:
            return True  # our pid but not our claim: a previous incarnation's (a restarted container)
    return age > STALE_S


def is_claimed(run_path: Path) -> bool:
    """Whether a live worker holds this run now (its student is running)."""
    path = run_path / CLAIM
    return path.exists() and not _stale(path)


class Claim:
    def __init__(self, run_path: Path):
        self.path = run_path / CLAIM
        self.token = uuid.uuid4().hex
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _is_stale(self) -> bool:
        return _stale(self.path)

    def acquire(self) -> bool:
        """Take the claim; False when a live owner holds it."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        body = json.dumps({"host": platform.node(), "pid": os.getpid(), "token": self.token, "since": time.time()})
        # the lock makes "check stale, remove, create" one step for racing workers
        with open(self.path.with_name(CLAIM + ".lock"), "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if self.path.exists():
                if not self._is_stale():
                    return False
                self.path.unlink()
            with open(self.path, "x") as f:
                f.write(body)
            _live_tokens.add(self.token)
        self._thread = threading.Thread(target=self._beat, name="claim-heartbeat", daemon=True)
        self._thread.start()
        return True

    def _beat(self) -> None:
        while not self._stop.wait(HEARTBEAT_S):
            try:
                os.utime(self.path)
            except FileNotFoundError:
                return

    def release(self) -> None:
        _live_tokens.discard(self.token)
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        try:
            if json.loads(self.path.read_text()).get("token") == self.token:
                self.path.unlink()
        except (OSError, json.JSONDecodeError):
            pass
