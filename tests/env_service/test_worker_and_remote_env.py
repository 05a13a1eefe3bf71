"""Env workers over zenoh: same trajectories as in-process envs, error replies, worker death."""

from __future__ import annotations

import time
import uuid
import warnings

import msgpack
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from env_service.launcher import WorkerProcess, free_tcp_port
from env_service.stump_tracks import StumpTracksEnv
from env_service.worker import EnvWorker
from protocol import EnvUnavailable, EnvWorkerDied, RemoteEnv, RemoteVectorEnv, SessionOptions, open_session
from protocol.env_messages import EnvResetRequest, EnvStepRequest
from protocol.errors import BadRequest, ErrorCode
from protocol.keys import Keys
from protocol.messages import ErrorReply

N_ENVS = 3
TASK = {"stump_height": 0.8, "obstacle_spacing": 1.5}
OTHER = {"stump_height": 0.0, "obstacle_spacing": 4.0}


def _ns() -> str:
    return f"test-env-{uuid.uuid4().hex[:10]}"


@pytest.fixture(scope="module")
def worker(tmp_path_factory):
    ns = _ns()
    log = tmp_path_factory.mktemp("worker") / "worker.log"
    proc = WorkerProcess(num_envs=N_ENVS, namespace=ns, worker_id="walkers", log_path=log).start()
    proc.namespace = ns
    try:
        yield proc
    finally:
        proc.kill()


def _remote(worker: WorkerProcess, **kw) -> RemoteVectorEnv:
    return RemoteVectorEnv(worker.worker_id, connect=worker.endpoint, namespace=worker.namespace, **kw)


def _actions(steps: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, (steps, N_ENVS, 4)).astype(np.float32)


def test_remote_vector_env_gives_bitwise_the_trajectories_of_a_local_sync_vector_env(worker):
    local = SyncVectorEnv([lambda: StumpTracksEnv(body="classic_bipedal")] * N_ENVS,
                          autoreset_mode=AutoresetMode.NEXT_STEP)
    with _remote(worker) as remote:
        assert remote.num_envs == N_ENVS and remote.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
        assert remote.single_observation_space == local.single_observation_space
        assert remote.single_action_space == local.single_action_space
        obs_r, info_r = remote.reset(seed=5, options={"task": TASK})
        obs_l, info_l = local.reset(seed=5, options={"task": TASK})
        assert obs_r.tobytes() == obs_l.tobytes()
        assert info_r["task"]["stump_height"].tolist() == [0.8] * N_ENVS
        autoresets = 0
        for t, a in enumerate(_actions(260)):
            if t == 20:  # a new task for env 1 from its next (auto)reset on, on both sides
                remote.set_task(1, OTHER)
                local.envs[1].set_task(OTHER)
            r = remote.step(a)
            loc = local.step(a)
            assert r[0].tobytes() == loc[0].tobytes(), f"observations differ at step {t}"
            assert r[1].dtype == np.float64 and r[1].tobytes() == loc[1].tobytes(), f"rewards differ at step {t}"
            assert np.array_equal(r[2], loc[2]) and np.array_equal(r[3], loc[3])
            assert np.array_equal(r[4]["return"], loc[4]["return"])
            autoresets += int(np.sum(r[2] | r[3]))
        assert autoresets >= 2  # random actions fall: autoresets were exercised
        assert remote.last_infos[1]["task"] == OTHER
    local.close()


def test_per_env_seeds_and_tasks_match_single_local_envs(worker):
    tasks = [TASK, OTHER, {"stump_height": 2.0, "obstacle_spacing": 0.5}]
    with _remote(worker) as remote:
        obs, infos = remote.reset(seed=[11, None, 3], options={"task": tasks})
        assert [i["task"] for i in remote.last_infos] == tasks
        steps = [remote.step(a)[0] for a in _actions(30, seed=1)]
    for i, seed in ((0, 11), (2, 3)):
        env = StumpTracksEnv()
        first, _ = env.reset(seed=seed, options={"task": tasks[i]})
        assert first.tobytes() == obs[i].tobytes()
        for a, o in zip(_actions(30, seed=1), steps):
            assert env.step(a[i])[0].tobytes() == o[i].tobytes()


def _raw_get(session, key: str, payload: bytes):
    for _ in range(50):
        for reply in session.get(key, payload=payload, timeout=5.0):
            if reply.ok is not None:
                return reply.ok.payload.to_bytes(), None
            return None, ErrorReply.decode(reply.err.payload.to_bytes())
        time.sleep(0.05)  # route not up yet
    raise AssertionError(f"no reply on {key}")


def _bad_requests(n: int):
    ok_actions = np.zeros((n, 4), np.float32)
    nan = ok_actions.copy()
    nan[0, 2] = np.nan
    yield "step", b"\x93\x01", ErrorCode.BAD_REQUEST
    yield "step", b"\xc1\xc1", ErrorCode.BAD_REQUEST
    yield "step", msgpack.packb({"v": 2, "client": "bad", "seq": 0}), ErrorCode.VERSION_MISMATCH
    yield "step", EnvStepRequest("bad", 0, np.zeros((n + 1, 4), np.float32)).encode(), ErrorCode.BAD_REQUEST
    yield "step", EnvStepRequest("bad", 1, np.zeros((n, 3), np.float32)).encode(), ErrorCode.BAD_REQUEST
    yield "step", EnvStepRequest("bad", 2, ok_actions, [{"stump_hieght": 1.0}] * n).encode(), ErrorCode.BAD_REQUEST
    yield "step", msgpack.packb({"v": 1, "client": "bad", "seq": 3,
                                 "actions": {"shape": [n, 4], "data": nan.tobytes()}}), ErrorCode.BAD_REQUEST
    yield "reset", EnvResetRequest("bad", 4, [0] * n, [{"height": 1.0}] * n).encode(), ErrorCode.BAD_REQUEST
    yield "reset", EnvResetRequest("bad", 5, [0] * (n - 1), [None] * (n - 1)).encode(), ErrorCode.BAD_REQUEST
    yield "reset", msgpack.packb({"v": 1, "client": "bad", "seq": 6, "seeds": ["0"] * n, "tasks": [None] * n}), \
        ErrorCode.BAD_REQUEST
    yield "spec", b"junk", ErrorCode.BAD_REQUEST


def test_bad_requests_get_error_replies_and_change_nothing(worker):
    actions = _actions(40, seed=2)
    reference = SyncVectorEnv([lambda: StumpTracksEnv()] * N_ENVS, autoreset_mode=AutoresetMode.NEXT_STEP)
    reference.reset(seed=1, options={"task": TASK})
    expected = [reference.step(a)[0].tobytes() for a in actions]
    keys = Keys()
    with _remote(worker) as remote, open_session(SessionOptions(connect=[worker.endpoint],
                                                                namespace=worker.namespace)) as session:
        remote.reset(seed=1, options={"task": TASK})
        got = [remote.step(a)[0].tobytes() for a in actions[:20]]
        for op, payload, code in _bad_requests(N_ENVS):
            body, error = _raw_get(session, keys.env(worker.worker_id, op), payload)
            assert error is not None, f"{op} {payload[:40]!r} was accepted"
            assert error.code is code and error.message, (op, error)
        got += [remote.step(a)[0].tobytes() for a in actions[20:]]
        assert got == expected  # the worker is up and no env moved on a rejected request
        with pytest.raises(BadRequest, match="unknown task parameter"):
            remote.reset(options={"task": {"stump_height": 1.0, "spacing": 2.0}})
        with pytest.raises(BadRequest, match="shape"):
            remote.step(np.zeros((N_ENVS, 5), np.float32))
    reference.close()


def test_a_resent_request_is_answered_from_the_cache_without_stepping_twice(worker):
    keys = Keys()
    with open_session(SessionOptions(connect=[worker.endpoint], namespace=worker.namespace)) as session:
        client = f"retry-{uuid.uuid4().hex[:6]}"
        _raw_get(session, keys.env(worker.worker_id, "reset"), EnvResetRequest(client, 0, [0] * N_ENVS,
                                                                                [None] * N_ENVS).encode())
        step = EnvStepRequest(client, 1, np.full((N_ENVS, 4), 0.5, np.float32)).encode()
        first, _ = _raw_get(session, keys.env(worker.worker_id, "step"), step)
        again, _ = _raw_get(session, keys.env(worker.worker_id, "step"), step)
        nxt, _ = _raw_get(session, keys.env(worker.worker_id, "step"),
                          EnvStepRequest(client, 2, np.full((N_ENVS, 4), 0.5, np.float32)).encode())
    assert first == again and nxt != first


def test_step_before_reset_is_a_bad_request_in_an_in_process_worker():
    port, ns = free_tcp_port(), _ns()
    with EnvWorker(SessionOptions(listen=[f"tcp/127.0.0.1:{port}"], namespace=ns), num_envs=2, worker_id="fresh"):
        with RemoteVectorEnv("fresh", connect=f"tcp/127.0.0.1:{port}", namespace=ns) as remote:
            with pytest.raises(BadRequest, match="reset first") as info:
                remote.step(np.zeros((2, 4)))
            assert info.value.code is ErrorCode.BAD_REQUEST
            obs, _ = remote.reset(seed=0)
            assert obs.shape == (2, 24)


def test_a_sigkilled_worker_is_a_clear_error_within_seconds(tmp_path):
    ns = _ns()
    proc = WorkerProcess(num_envs=1, namespace=ns, log_path=tmp_path / "w.log").start()
    try:
        with RemoteEnv(proc.worker_id, connect=proc.endpoint, namespace=ns) as env:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                check_env(env, skip_render_check=True)  # a remote env is a gymnasium env too
            assert all("infinity" in str(w.message) for w in caught)
            obs, info = env.reset(seed=0, options={"task": TASK})
            assert obs.shape == (24,) and info["task"] == TASK
            obs, reward, terminated, truncated, info = env.step(np.zeros(4, np.float32))
            assert isinstance(reward, float) and not terminated
            proc.kill()
            start = time.monotonic()
            with pytest.raises(EnvWorkerDied, match="is gone"):
                env.step(np.zeros(4, np.float32))
            assert time.monotonic() - start < 3.0
            with pytest.raises(EnvWorkerDied):  # and every later call, at once
                env.reset()
    finally:
        proc.kill()


def test_sigterm_stops_a_worker_cleanly_and_learners_see_it_leave(tmp_path):
    ns = _ns()
    proc = WorkerProcess(num_envs=2, namespace=ns, worker_id="leaving", log_path=tmp_path / "w.log").start()
    try:
        with RemoteVectorEnv("leaving", connect=proc.endpoint, namespace=ns) as remote:
            remote.reset(seed=0)
            assert remote.worker_alive
            assert proc.terminate(timeout=15) == 0
            with pytest.raises(EnvWorkerDied):
                remote.step(np.zeros((2, 4)))
    finally:
        proc.kill()


def test_no_worker_is_env_unavailable_not_a_hang():
    start = time.monotonic()
    with pytest.raises(EnvUnavailable, match="did not become ready"):
        RemoteVectorEnv("nobody", connect=f"tcp/127.0.0.1:{free_tcp_port()}", namespace=_ns(), ready_timeout=0.5)
    assert time.monotonic() - start < 3.0
