"""Parkour served by an env worker process (`tma env serve --env parkour`): the same episodes as in
process (dry and wet), through RemoteEnv and RemoteVectorEnv, and clear errors for bad Parkour tasks."""

from __future__ import annotations

import uuid

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from env_service.launcher import WorkerProcess
from env_service.parkour.env import ParkourEnv
from protocol import RemoteEnv, RemoteVectorEnv
from protocol.errors import BadRequest

TASK = {"cppn_input_0": -0.3, "cppn_input_1": 0.9, "cppn_input_2": 0.2, "creepers_height": 2.0,
        "creepers_spacing": 1.0}
BODY = "climbing_chest_profile_chimpanzee"


@pytest.fixture(scope="module")
def worker(tmp_path_factory):
    ns = f"test-parkour-{uuid.uuid4().hex[:10]}"
    log = tmp_path_factory.mktemp("pk-worker") / "worker.log"
    proc = WorkerProcess(num_envs=2, env_name="parkour", body=BODY, namespace=ns, worker_id="climbers",
                         log_path=log).start()
    proc.namespace = ns
    try:
        yield proc
    finally:
        proc.kill()


def test_remote_vector_parkour_gives_the_local_trajectories(worker):
    local = SyncVectorEnv([lambda: ParkourEnv(body=BODY)] * 2, autoreset_mode=AutoresetMode.NEXT_STEP)
    actions = np.random.default_rng(3).uniform(-1, 1, (120, 2, 8)).astype(np.float32)
    with RemoteVectorEnv(worker.worker_id, connect=worker.endpoint, namespace=worker.namespace) as remote:
        assert remote.single_observation_space == local.single_observation_space
        assert remote.single_action_space.shape == (8,)
        obs_r, _ = remote.reset(seed=2, options={"task": TASK})
        obs_l, _ = local.reset(seed=2, options={"task": TASK})
        assert obs_r.tobytes() == obs_l.tobytes()
        ends = 0
        for a in actions:
            out_r, out_l = remote.step(a), local.step(a)
            for x, y in zip(out_r[:4], out_l[:4]):
                assert np.asarray(x).tobytes() == np.asarray(y).tobytes()
            ends += int(np.sum(out_r[2]))
        assert ends >= 1  # random grasps let go: the climbers fall, and autoreset takes over
    local.close()


def test_a_bad_parkour_task_is_a_bad_request_and_the_worker_serves_on(worker):
    with RemoteVectorEnv(worker.worker_id, connect=worker.endpoint, namespace=worker.namespace) as env:
        with pytest.raises(BadRequest, match="unknown Parkour task parameter"):
            env.reset(seed=0, options={"task": {"stump_height": 1.0}})
        obs, _ = env.reset(seed=0, options={"task": dict(TASK, water_level=1.0)})  # flooded: runs, heads under
        assert obs.shape == (2, 44) and (obs[:, 4] == 1.0).all()
        obs, info = env.reset(seed=0, options={"task": TASK})
        assert obs.shape == (2, 44) and info["task"]["creepers_height"][0] == 2.0


def test_remote_env_runs_a_parkour_walker_in_water(tmp_path):
    ns = f"test-parkour-{uuid.uuid4().hex[:10]}"
    proc = WorkerProcess(num_envs=1, env_name="parkour", namespace=ns, log_path=tmp_path / "w.log").start()
    try:
        local = ParkourEnv(body="classic_bipedal")
        with RemoteEnv(proc.worker_id, connect=proc.endpoint, namespace=ns) as remote:
            assert remote.observation_space.shape == (36,)
            wet = dict(TASK, water_level=0.85)  # the legs in the water, 1.5 m deep
            obs_r, _ = remote.reset(seed=1, options={"task": wet})
            obs_l, _ = local.reset(seed=1, options={"task": wet})
            assert obs_r.tobytes() == obs_l.tobytes() and local.water.active
            for a in np.random.default_rng(0).uniform(-1, 1, (50, 4)).astype(np.float32):
                r, l = remote.step(a), local.step(a)
                assert r[0].tobytes() == l[0].tobytes() and r[1] == l[1]
    finally:
        proc.kill()
