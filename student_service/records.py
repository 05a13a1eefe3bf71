"""What the training loop writes and records: the JSON-lines log and the curriculum samples."""

from __future__ import annotations

import copy
import json
import os
import threading
from pathlib import Path
from typing import Any, Callable, Sequence


def local_curriculum(teacher: Any) -> Any:
    """The in-process curriculum behind a local teacher (``LocalTeacher.curriculum``), else None."""
    curriculum = getattr(teacher, "curriculum", None)
    if callable(getattr(curriculum, "state_dict", None)) and callable(getattr(curriculum, "non_exploratory_samples", None)):
        return curriculum
    return None


class JsonLog:
    """Append-only JSON lines; ``truncate_to`` cuts what a crashed run wrote after its checkpoint."""

    def __init__(self, path: Path, truncate_to: int | None = None,
                 mirrors: Sequence[Callable[[dict[str, Any]], None]] = ()):
        """``mirrors`` also receive every record (e.g. :class:`student_service.tensorboard.TensorBoardMirror`)."""
        self.path = path
        if truncate_to is not None and path.exists():
            os.truncate(path, truncate_to)
        self._file = open(path, "ab")
        self._mirrors = list(mirrors)

    def write(self, record: dict[str, Any]) -> None:
        self._file.write(json.dumps(record, separators=(",", ":")).encode() + b"\n")
        for mirror in self._mirrors:
            mirror(record)

    def tell(self) -> int:
        self._file.flush()
        return self._file.tell()

    def close(self) -> None:
        self._file.close()


class CurriculumRecorder:
    """Non-exploratory samples of the teacher for the curriculum record, without new protocol:
    a local teacher's curriculum is asked directly; for a remote one the samples come from the
    monitor messages the daemon publishes (a few per message, so a record fills within seconds
    to a minute depending on the daemon's monitor interval)."""

    def __init__(self, teacher: Any, n: int):
        self.n = n
        curriculum = local_curriculum(teacher)
        self._local = curriculum.non_exploratory_samples if curriculum is not None else None
        self._pending: list[dict[str, Any]] = []
        self._lock = threading.Lock()
        self.source = "local" if self._local is not None else None
        if self._local is None and hasattr(teacher, "subscribe_monitor"):
            teacher.subscribe_monitor(self._on_monitor)
            self.source = "monitor"

    def _on_monitor(self, message: dict[str, Any]) -> None:
        samples = message.get("samples") or []
        with self._lock:
            for record in self._pending:
                room = self.n - len(record["samples"])
                if room > 0 and samples:
                    record["samples"].extend([list(map(float, s)) for s in samples[:room]])
                    record["messages"] += 1

    def request(self, step: int) -> None:
        record = {"kind": "curriculum", "step": step, "source": self.source, "samples": [], "messages": 0}
        if self._local is not None:
            record["samples"] = [list(map(float, s)) for s in self._local(self.n)]
        with self._lock:
            self._pending.append(record)

    def ready(self, final: bool = False) -> list[dict[str, Any]]:
        """Records that hold their ``n`` samples (every record when ``final``)."""
        with self._lock:
            out = [r for r in self._pending if final or len(r["samples"]) >= self.n]
            self._pending = [r for r in self._pending if r not in out]
        for r in out:
            r["complete"] = len(r["samples"]) >= self.n
        return out

    def state(self) -> list[dict[str, Any]]:
        with self._lock:
            return copy.deepcopy(self._pending)

    def load_state(self, pending: list[dict[str, Any]]) -> None:
        with self._lock:
            self._pending = copy.deepcopy(pending)

    def incomplete(self) -> int:
        with self._lock:
            return sum(len(r["samples"]) < self.n for r in self._pending)
