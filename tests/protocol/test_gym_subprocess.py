"""``TeacherWrapper.factory``: envs in worker processes (gymnasium AsyncVectorEnv, SB3 SubprocVecEnv),
each with a client of its own, against a real daemon process.

Every finished episode the main process sees is counted once at the daemon (the same task ids), and
the episode each worker had in progress when the vector env closed is released, so nothing stays
pending.
"""

from __future__ import annotations

import functools
import pickle
import re

import gymnasium
import numpy as np
import pytest

from protocol import TeacherClient
from protocol.gym import TeacherEnvFactory, TeacherWrapper
from student_service.testing import POINT_GOAL_SPACE, PointGoalEnv
from teacher_service.store import DaemonStore

ENV_FN = functools.partial(PointGoalEnv, max_steps=15)


def _create(daemon, name: str) -> TeacherClient:
    client = TeacherClient(name, connect=daemon.endpoint, namespace=daemon.namespace).open()
    client.wait_until_ready(30)
    client.create("random", POINT_GOAL_SPACE, "low", seed=0)
    return client


def _logged(daemon, name: str) -> tuple[list[int], list[int], set[str]]:
    """(reported task ids, released task ids, clients that sampled) from the daemon's log."""
    events = DaemonStore(daemon.state_dir).curriculum(name).all_events()
    reported = [r["task_id"] for e in events if e["op"] == "report" for r in e["reports"]]
    released = [t for e in events if e["op"] == "release" for t in e["task_ids"]]
    return reported, released, {e["client"] for e in events if e["op"] == "sample"}


def test_factory_is_picklable_and_checks_its_arguments():
    thunk = TeacherWrapper.factory(ENV_FN, "cur", connect="tcp/127.0.0.1:1", report_batch_size=4)
    again = pickle.loads(pickle.dumps(thunk))
    assert isinstance(again, TeacherEnvFactory) and again.client_kwargs == {"report_batch_size": 4}
    with pytest.raises(ValueError, match="client_prefix"):
        TeacherWrapper.factory(ENV_FN, "cur", client_id="shared")
    with pytest.raises(ValueError):
        TeacherWrapper.factory(ENV_FN, "bad/name")
    with pytest.raises(TypeError):
        TeacherWrapper.factory("tma/StumpTracks-v0", "cur")
    with pytest.raises(TypeError):
        TeacherWrapper.factory(ENV_FN, "cur", wrap="ClipAction")


def test_async_vector_env_four_workers_count_every_episode_once(daemon_process):
    """Batched reports and a prefetch queue in each worker: closing flushes the one and releases the other."""
    name = "async"
    control = _create(daemon_process, name)
    try:
        thunk = TeacherWrapper.factory(ENV_FN, name, connect=daemon_process.endpoint,
                                       namespace=daemon_process.namespace, client_prefix="async",
                                       report_batch_size=4, prefetch=2)
        envs = gymnasium.vector.AsyncVectorEnv([thunk] * 4, context="spawn")
        rng = np.random.default_rng(0)
        finished: list[int] = []
        try:
            envs.reset(seed=1)
            for _ in range(120):
                _, _, terminated, truncated, infos = envs.step(rng.uniform(-1, 1, size=(4, 1)))
                done = terminated | truncated
                reported = infos.get("_teacher_return", np.zeros(4, dtype=bool))
                assert np.array_equal(done, reported)  # each finished episode was reported
                if done.any():
                    finished.extend(int(t) for t in infos["teacher_task_id"][done])
        finally:
            envs.close()  # workers release the episode in progress, flush and close their clients
        in_progress = int(np.sum(~done))  # with next-step autoreset, an env done at the last step has no task yet
        stats = control.stats()
        assert stats["episodes"] == len(finished) >= 30
        # released: the episodes in progress, and the prefetched tasks never handed out (at most 1 per worker)
        assert in_progress <= stats["released"] <= in_progress + 4 and stats["pending"] == 0
        assert stats["samples"] == stats["episodes"] + stats["released"]
        assert stats["clients"] == 4
    finally:
        control.close()
    reported, released, clients = _logged(daemon_process, name)
    assert sorted(reported) == sorted(finished) and len(set(reported)) == len(reported)
    assert len(released) == stats["released"]
    assert len(clients) == 4 and all(re.fullmatch(r"async-\d+-[0-9a-f]{10}", c) for c in clients)


def test_each_call_of_a_factory_gets_a_new_client_id(daemon_process):
    control = _create(daemon_process, "ids")
    thunk = TeacherWrapper.factory(ENV_FN, "ids", connect=daemon_process.endpoint, namespace=daemon_process.namespace,
                                   wrap=gymnasium.wrappers.ClipAction)
    first, restarted = thunk(), thunk()  # a worker and its replacement, in one process here
    try:
        assert isinstance(first, gymnasium.wrappers.ClipAction) and isinstance(first.env, TeacherWrapper)
        assert first.env.client.client_id != restarted.env.client.client_id
        first.reset(seed=0)
        restarted.reset(seed=0)
        assert first.env.task.id != restarted.env.task.id
    finally:
        first.close()
        restarted.close()
        stats = control.stats()
        control.close()
    assert (stats["released"], stats["pending"]) == (2, 0)


def test_sb3_subproc_vec_env_counts_every_episode_once(daemon_process):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import SubprocVecEnv

    name = "sb3"
    control = _create(daemon_process, name)
    try:
        thunk = TeacherWrapper.factory(ENV_FN, name, connect=daemon_process.endpoint,
                                       namespace=daemon_process.namespace, client_prefix="sb3")
        venv = SubprocVecEnv([thunk] * 2, start_method="spawn")
        rng = np.random.default_rng(0)
        finished: list[int] = []
        try:
            venv.seed(3)
            venv.reset()
            for _ in range(100):
                _, _, dones, infos = venv.step(rng.uniform(-1, 1, size=(2, 1)).astype(np.float32))
                for done, info in zip(dones, infos):
                    assert bool(done) == ("teacher_return" in info)
                    if done:
                        finished.append(int(info["teacher_task_id"]))
        finally:
            venv.close()
        stats = control.stats()
        assert stats["episodes"] == len(finished) >= 12
        # SB3 resets a finished env at once, so both workers had an episode in progress at close
        assert (stats["released"], stats["pending"], stats["clients"]) == (2, 0, 2)
    finally:
        control.close()
    reported, released, clients = _logged(daemon_process, name)
    assert sorted(reported) == sorted(finished) and len(released) == 2 and len(clients) == 2
