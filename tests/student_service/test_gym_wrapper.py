"""protocol.gym: TeacherWrapper and TeacherVectorEnv with any task-settable env; the SB3 example."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import gymnasium
import numpy as np
import pytest

from protocol.gym import TeacherVectorEnv, TeacherWrapper
from student_service.testing import POINT_GOAL_SPACE, PointGoalEnv
from teacher_service.local import LocalTeacher

ROOT = Path(__file__).resolve().parents[2]


class OptionsOnly(PointGoalEnv):
    """An env that takes its task only through reset options."""

    set_task = None  # type: ignore[assignment]

    def reset(self, *, seed=None, options=None):
        self.seen_options = options
        if options and "task" in options:
            PointGoalEnv.set_task(self, options["task"])
        return super().reset(seed=seed)


class Spy:
    def __init__(self, teacher):
        self.teacher, self.reports = teacher, []

    def sample_task(self):
        return self.teacher.sample_task()

    def report_episode(self, task, episodic_return, success=None, length=None):
        self.reports.append((task.id, episodic_return, success, length))
        self.teacher.report_episode(task, episodic_return, success=success, length=length)


def random_steps(env, n, seed=0):
    rng = np.random.default_rng(seed)
    episodes, ret, length = [], 0.0, 0
    env.reset(seed=seed)
    for _ in range(n):
        _, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, size=1))
        ret, length = ret + reward, length + 1
        if terminated or truncated:
            episodes.append((info["teacher_task_id"], ret, info["success"], length))
            assert info["teacher_return"] == pytest.approx(ret)
            ret, length = 0.0, 0
            env.reset()
    return episodes


@pytest.mark.parametrize("env_cls, via", [(PointGoalEnv, "set_task"), (OptionsOnly, "options")])
def test_wrapper_sets_each_task_and_reports_each_finished_episode(env_cls, via):
    teacher = LocalTeacher("random", POINT_GOAL_SPACE, "low", seed=3)
    spy = Spy(teacher)
    env = TeacherWrapper(gymnasium.wrappers.TimeLimit(env_cls(max_steps=1000), 25), spy)
    assert env.task_via == via
    episodes = random_steps(env, 400)
    assert spy.reports == episodes and len(episodes) >= 16
    assert env.episodes_reported == len(episodes) == teacher.stats()["episodes"]
    assert env.unwrapped.task == env.task.named  # the current task reached the env
    if via == "options":
        assert env.unwrapped.seen_options == {"task": env.task.named}
    # an episode abandoned by an early reset is not reported
    env.step(np.zeros(1))
    env.reset()
    assert teacher.stats()["episodes"] == len(episodes)


def test_vector_env_shares_one_client_and_reports_every_sub_env_episode():
    teacher = LocalTeacher("random", POINT_GOAL_SPACE, "low", seed=4)
    spy = Spy(teacher)
    venv = TeacherVectorEnv([lambda: PointGoalEnv(max_steps=20)] * 3, spy)
    venv.reset(seed=1)
    ids = {env.task.id for env in venv.envs}
    assert len(ids) == 3  # each sub-env got its own task
    rng = np.random.default_rng(0)
    finished = 0
    for _ in range(200):
        _, _, terminated, truncated, _ = venv.step(rng.uniform(-1, 1, size=(3, 1)))
        finished += int(np.sum(terminated | truncated))
    assert venv.episodes_reported == finished == len(spy.reports) == teacher.stats()["episodes"] >= 30
    assert len({r[0] for r in spy.reports}) == len(spy.reports)
    venv.close()


def test_bad_task_via():
    with pytest.raises(ValueError):
        TeacherWrapper(PointGoalEnv(), None, task_via="magic")


def test_protocol_does_not_import_gymnasium_until_asked():
    code = ("import sys, protocol; assert 'gymnasium' not in sys.modules; "
            "from protocol import TeacherWrapper; assert 'gymnasium' in sys.modules; "
            "assert 'env_service' not in sys.modules")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert out.returncode == 0, out.stderr[-2000:]


def test_sb3_ppo_example_trains_with_a_teacher_daemon(daemon_process):
    pytest.importorskip("stable_baselines3")
    cmd = [sys.executable, str(ROOT / "examples" / "sb3_ppo_with_teacher.py"), "--connect", daemon_process.endpoint,
           "--namespace", daemon_process.namespace, "--teacher", "alp_gmm", "--steps", "400", "--n-envs", "2",
           "--n-steps", "100", "--batch-size", "100", "--hidden", "32", "32", "--max-episode-steps", "40"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=180, cwd=ROOT,
                         env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["steps"] == 400
    assert result["episodes_reported"] == result["daemon_episodes"] >= 10
