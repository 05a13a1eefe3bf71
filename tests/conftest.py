"""Shared fixtures: real daemon processes on loopback, each on its own port and namespace, and a
test-only teacher that learns from the episode score."""

from __future__ import annotations

import uuid
from pathlib import Path

import numpy as np
import pytest

from protocol import SessionOptions
from teacher_service.daemon import TeacherDaemon
from teacher_service.launcher import DaemonProcess, free_tcp_port
from teacher_service.teachers.base import Teacher
from teacher_service.teachers.registry import TEACHERS


@pytest.fixture
def namespace() -> str:
    return f"test-{uuid.uuid4().hex[:10]}"


@pytest.fixture
def daemon_process(tmp_path: Path, namespace: str):
    """A teacher daemon in its own process, with a state dir; monitor messages twice a second."""
    daemon = DaemonProcess(free_tcp_port(), tmp_path / "state", namespace=namespace,
                           extra_args=["--monitor-interval", "0.5"], log_path=tmp_path / "daemon.log")
    daemon.start()
    try:
        yield daemon
    finally:
        daemon.kill()


@pytest.fixture
def start_daemon_in_process(tmp_path: Path, namespace: str):
    """Start teacher daemons in this process (``start(monitor_interval_s=0.5)``); stopped at the end."""
    started: list[TeacherDaemon] = []

    def start(monitor_interval_s: float = 0.5) -> TeacherDaemon:
        port = free_tcp_port()
        daemon = TeacherDaemon(SessionOptions(listen=[f"tcp/127.0.0.1:{port}"], namespace=namespace),
                               tmp_path / f"state{len(started) or ''}", monitor_interval_s=monitor_interval_s)
        daemon.start()
        daemon.endpoint = f"tcp/127.0.0.1:{port}"  # type: ignore[attr-defined]
        started.append(daemon)
        return daemon

    try:
        yield start
    finally:
        for daemon in started:
            daemon.stop()


@pytest.fixture
def daemon_in_process(start_daemon_in_process):
    """A teacher daemon in this process (for tests that inspect its internals)."""
    return start_daemon_in_process()


class ScoreProbe(Teacher):
    """A test-only teacher that learns from the learner's score, on both kinds of space: half its
    tasks replay the task with the highest score so far (train), half are new uniform draws that
    are explore-only (``train`` false), like robust PLR's.  Deterministic from its seed."""

    name = "score_probe"
    label = "ScoreProbe"
    summary = "test only: replays the best-scored task, explores new ones without training"
    space_kinds = frozenset({"continuous", "discrete"})
    score_source = "score"

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.scores: dict[tuple[float, ...], float] = {}
        self.updates: list[tuple[list[float], float, bool, float]] = []  # every episodic_update's arguments

    def sample_task(self):
        return self.sample_with_train_flag()[0]

    def sample_with_train_flag(self):
        if self.scores and self.rng.random() < 0.5:
            return np.array(max(self.scores, key=self.scores.get)), True
        return self.space.uniform(self.rng), False

    def episodic_update(self, task, episodic_return, success, score=None):
        assert score is not None, "a score teacher is never given None"
        self.scores[tuple(float(v) for v in task)] = float(score)
        self.updates.append(([float(v) for v in task], float(episodic_return), bool(success), float(score)))

    def non_exploratory_sample(self, rng):
        return self.space.uniform(rng)

    def _state(self):
        return {"scores": [[list(k), v] for k, v in self.scores.items()],
                "updates": [list(u) for u in self.updates]}

    def _load_state(self, state):
        self.scores = {tuple(k): float(v) for k, v in state["scores"]}
        self.updates = [(list(t), float(r), bool(s), float(c)) for t, r, s, c in state["updates"]]

    def describe(self):
        return {"scored_tasks": len(self.scores)}


@pytest.fixture
def score_teacher():
    """ScoreProbe registered for the test (in this process: LocalTeacher, an in-process daemon)."""
    TEACHERS[ScoreProbe.name] = ScoreProbe
    try:
        yield ScoreProbe
    finally:
        TEACHERS.pop(ScoreProbe.name, None)
