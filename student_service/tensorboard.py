"""Optional TensorBoard output of a training run: a mirror of the JSON-lines log as scalars.

The run's ``log.jsonl`` stays the record of truth; this only re-plots it. Needs the
``tensorboard`` package (``pip install '.[tensorboard]'``). Scalars, all against env steps:

* ``train/return``, ``train/episode_length``, ``train/success`` (one point per episode),
* ``eval/percent_mastered``, ``eval/mean_return`` (one per evaluation),
* ``timing/steps_per_s`` and ``losses/<name>`` (one per timing record).

A resumed run writes again the points logged between its last checkpoint and the interruption
(the JSON log cuts them; TensorBoard shows both, on the same steps).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

INSTALL_HINT = "TensorBoard logging needs the tensorboard package: pip install '.[tensorboard]'"


class TensorBoardMirror:
    def __init__(self, log_dir: str | Path):
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError as e:  # torch raises ImportError itself when tensorboard is absent
            raise ImportError(INSTALL_HINT) from e
        self.writer = SummaryWriter(str(log_dir))

    def __call__(self, record: dict[str, Any]) -> None:
        kind, step, add = record.get("kind"), record.get("step", 0), self.writer.add_scalar
        if kind == "episode":
            add("train/return", record["return"], step)
            add("train/episode_length", record["length"], step)
            if record.get("success") is not None:
                add("train/success", float(record["success"]), step)
        elif kind == "eval":
            add("eval/percent_mastered", record["percent_mastered"], step)
            if record.get("returns"):
                add("eval/mean_return", sum(record["returns"]) / len(record["returns"]), step)
        elif kind == "timing":
            add("timing/steps_per_s", record["steps_per_s"], step)
            for name, value in (record.get("losses") or {}).items():
                add(f"losses/{name}", value, step)

    def close(self) -> None:
        self.writer.close()
