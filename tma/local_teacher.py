"""The in-process teacher of ``tma student train --teacher local:NAME``.

``tma`` sits on top of every package, so it is the one place that joins a student to
``teacher_service`` in one process: :func:`local_teacher` is the factory that ``tma.cli`` gives to
``student_service.cli.add_parser``.  It builds a ``teacher_service.local.LocalTeacher`` and imports
teacher_service only when called, so building the command line stays light.
"""

from __future__ import annotations

from typing import Any


def local_teacher(teacher: str, space: str, expert_knowledge: str, *, hyperparameters: dict[str, Any],
                  seed: int, rugged_seed: int | None, client_id: str) -> Any:
    """A ``LocalTeacher`` (an in-process curriculum with the methods of ``protocol.TeacherClient``)."""
    from teacher_service.local import LocalTeacher

    return LocalTeacher(teacher, space, expert_knowledge, hyperparameters=hyperparameters, seed=seed,
                        rugged_seed=rugged_seed, client_id=client_id)
