"""``tma router`` SIGKILLed and restarted on the same port under a routed deployment.

Everything reaches everything else only through the router: the teacher daemon (in client mode,
or in peer mode connected to the router), an env worker in client mode, two episode clients in
client mode (``episode_client.py``) and this test's own teacher client and ``RemoteEnv``, also in
client mode.  Mid-run the router is SIGKILLed and a new one started on the same port.  Nobody is
restarted or told: the daemon, the worker and every client reconnect by themselves.  Afterwards
every episode the clients were acknowledged is counted exactly once (daemon stats and its log),
and the same ``RemoteEnv`` object goes on stepping the episode it had started, with the
observations an uninterrupted local env gives for the same seed, task and actions (the worker kept
its env; the step in flight was not applied twice).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from protocol import SessionOptions, TeacherClient
from protocol.remote_env import EnvWorkerDied, RemoteEnv
from protocol.service_process import ServiceProcess
from env_service.launcher import WorkerProcess
from teacher_service.launcher import DaemonProcess, free_tcp_port
from teacher_service.store import DaemonStore

HERE = Path(__file__).parent
EPISODES = 300
TASK = {"stump_height": 1.0, "obstacle_spacing": 3.0}


class RouterProcess(ServiceProcess):
    what = "zenoh router"

    def __init__(self, endpoint: str, log_path: Path):
        super().__init__(log_path)
        self.endpoint = endpoint

    def command(self) -> list[str]:
        return [sys.executable, "-m", "tma", "router", "--listen", self.endpoint]


def _wait_for_episodes(client: TeacherClient, at_least: int, timeout: float = 60.0) -> int:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        episodes = client.stats()["episodes"]
        if episodes >= at_least:
            return episodes
        time.sleep(0.05)
    raise AssertionError(f"the clients did not reach {at_least} episodes")


def _local_trajectory(actions: list[np.ndarray]) -> list[np.ndarray]:
    """Observations of an in-process Stump Tracks env for seed 0, TASK and ``actions``."""
    import gymnasium

    import env_service

    env = gymnasium.make(env_service.ENV_ID, body="classic_bipedal", disable_env_checker=True)
    try:
        obs, _ = env.reset(seed=0, options={"task": TASK})
        out = [obs]
        for action in actions:
            out.append(env.step(action)[0])
        return out
    finally:
        env.close()


@pytest.mark.slow
@pytest.mark.parametrize("daemon_mode", ["client", "peer"])
def test_router_sigkill_and_restart_loses_nothing(tmp_path: Path, namespace: str, daemon_mode: str):
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    routed = ["--mode", daemon_mode, "--connect", endpoint]
    router = RouterProcess(endpoint, tmp_path / "router.log").start()
    daemon = worker = None
    episode_clients: list[subprocess.Popen] = []
    rng = np.random.default_rng(0)
    actions = [rng.uniform(-1, 1, 4).astype(np.float32) for _ in range(40)]
    try:
        daemon = DaemonProcess(free_tcp_port(), tmp_path / "state", namespace=namespace, extra_args=routed,
                               log_path=tmp_path / "daemon.log").start()
        worker = WorkerProcess(namespace=namespace, worker_id="routed-env", log_path=tmp_path / "worker.log",
                               extra_args=["--mode", "client", "--connect", endpoint]).start()
        options = SessionOptions(connect=[endpoint], mode="client", namespace=namespace)
        with TeacherClient("routed", session_options=options, retry_deadline=60) as control, \
                RemoteEnv("routed-env", session_options=options, ready_timeout=30.0, reconnect_timeout=30.0) as env:
            control.wait_until_ready(30)
            control.create("random", "stump_tracks", seed=5)
            observed = [env.reset(seed=0, options={"task": TASK})[0]]
            for action in actions[:20]:
                observed.append(env.step(action)[0])
            episode_clients = [subprocess.Popen([sys.executable, str(HERE / "episode_client.py"), endpoint, namespace,
                                                 "routed", str(EPISODES), str(tmp_path / f"client{i}.json"),
                                                 str(batch), "client"])
                               for i, batch in enumerate((1, 5))]
            seen = _wait_for_episodes(control, EPISODES // 3)
            router.kill()
            assert seen < 2 * EPISODES, "the run finished before the router died; make it longer"
            time.sleep(0.5)
            router.start()
            for action in actions[20:]:  # the same RemoteEnv, the same episode, no reset
                observed.append(env.step(action)[0])
            assert [c.wait(timeout=120) for c in episode_clients] == [0, 0]
            assert daemon.process.poll() is None and worker.process.poll() is None  # nobody was restarted
            stats = control.stats()
    finally:
        for c in episode_clients:
            if c.poll() is None:
                c.kill()
        for process in (worker, daemon, router):
            if process is not None:
                process.kill()

    reported = [tid for i in range(2) for tid in json.loads((tmp_path / f"client{i}.json").read_text())["reported"]]
    assert len(reported) == len(set(reported)) == 2 * EPISODES
    assert stats["episodes"] == 2 * EPISODES and stats["pending"] == 0  # each acknowledged episode counted once
    logged = Counter(r["task_id"] for e in DaemonStore(tmp_path / "state").curriculum("routed").all_events()
                     if e["op"] == "report" for r in e["reports"])
    assert logged == Counter(reported)
    expected = _local_trajectory(actions)
    assert len(observed) == len(expected)
    for step, (remote, local) in enumerate(zip(observed, expected)):
        np.testing.assert_array_equal(remote, local, err_msg=f"observation {step} differs")


@pytest.mark.slow
def test_a_routed_worker_that_dies_is_not_mistaken_for_a_router_restart(tmp_path: Path, namespace: str):
    """Behind a router a lost token may be the router's doing, so the client waits for the worker;
    but a worker that does not come back is EnvWorkerDied after ``reconnect_timeout``, and one that
    comes back as another process (restarted under the same id, its envs reset) is EnvWorkerDied at
    its first reply, never a silent switch to a fresh env."""
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = RouterProcess(endpoint, tmp_path / "router.log").start()
    worker = WorkerProcess(namespace=namespace, worker_id="reborn", log_path=tmp_path / "worker.log",
                           extra_args=["--mode", "client", "--connect", endpoint])
    options = SessionOptions(connect=[endpoint], mode="client", namespace=namespace)
    try:
        worker.start()
        with RemoteEnv("reborn", session_options=options, reconnect_timeout=1.0) as impatient, \
                RemoteEnv("reborn", session_options=options, reconnect_timeout=60.0) as patient:
            for env in (impatient, patient):
                env.reset(seed=0, options={"task": TASK})
                env.step(np.zeros(4, np.float32))
            worker.kill()
            start = time.monotonic()
            with pytest.raises(EnvWorkerDied, match="unseen for 1 s through the router"):
                impatient.step(np.zeros(4, np.float32))
            assert 1.0 <= time.monotonic() - start < 10.0
            worker.start()  # the same id, another process
            with pytest.raises(EnvWorkerDied, match="was restarted"):
                patient.step(np.zeros(4, np.float32))
            with pytest.raises(EnvWorkerDied):  # and it stays dead for this client
                patient.reset(seed=0)
    finally:
        worker.kill()
        router.kill()
