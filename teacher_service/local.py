"""``LocalTeacher``: an in-process curriculum with the same methods as ``protocol.TeacherClient``.

A training loop written against ``sample_task`` / ``report_episode`` / ``flush`` runs unchanged with
a remote teacher or with this one.  Both share the buffering logic (``protocol.client.BufferedTeacher``)
and feed the same events to a :class:`Curriculum`, so for the same seed and the same calls they
produce the same tasks.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

from protocol.client import BufferedTeacher
from protocol.errors import InvalidConfig, UnknownTask, UnknownTeacher
from protocol.messages import CreateSpec, EpisodeReport

from .curriculum import Curriculum, CurriculumConfigError, UnknownTaskError


class LocalTeacher(BufferedTeacher):
    def __init__(self, teacher: str, space: str | Mapping[str, Any], expert_knowledge: str = "low", *,
                 hyperparameters: Mapping[str, Any] | None = None, seed: int = 0, scale_reward: bool = False,
                 rugged_seed: int | None = None, name: str = "local", client_id: str = "local",
                 report_batch_size: int = 1, prefetch: int = 0):
        super().__init__(client_id, report_batch_size, prefetch)
        spec = CreateSpec(teacher=teacher, space=space if isinstance(space, str) else dict(space),
                          expert_knowledge=expert_knowledge, hyperparameters=dict(hyperparameters or {}),
                          seed=seed, scale_reward=scale_reward, rugged_seed=rugged_seed)
        try:
            self.curriculum = Curriculum(name, spec)
        except CurriculumConfigError as exc:
            raise (UnknownTeacher if exc.unknown_teacher else InvalidConfig)(str(exc)) from None

    @classmethod
    def from_curriculum(cls, curriculum: Curriculum, client_id: str = "local", report_batch_size: int = 1,
                        prefetch: int = 0) -> "LocalTeacher":
        """Drive an existing curriculum object (e.g. one rebuilt from a daemon's log)."""
        self = cls.__new__(cls)
        BufferedTeacher.__init__(self, client_id, report_batch_size, prefetch)
        self.curriculum = curriculum
        return self

    def _space_names(self) -> tuple[str, ...]:
        return self.curriculum.space.names

    def _send_sample(self, seq: int, n: int) -> list[tuple[int, Sequence[float]]]:
        tasks, event = self.curriculum.sample_event(self.client_id, seq, n)
        return tasks if event is None else self.curriculum.apply(event)

    def _send_report(self, seq: int, reports: list[EpisodeReport]) -> None:
        try:
            event = self.curriculum.report_event(self.client_id, seq, reports)
        except UnknownTaskError as exc:
            raise UnknownTask(str(exc)) from None
        if event is not None:
            self.curriculum.apply(event)

    def describe(self) -> dict[str, Any]:
        return self.curriculum.describe()

    def stats(self) -> dict[str, Any]:
        return self.curriculum.stats()

    def snapshot(self) -> str:
        return self.curriculum.digest()

    def close(self, flush: bool = True) -> None:
        if flush:
            self.flush()

    def __enter__(self) -> "LocalTeacher":
        return self

    def __exit__(self, exc_type: Any, *rest: Any) -> None:
        self.close(flush=exc_type is None)
