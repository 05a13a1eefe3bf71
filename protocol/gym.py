"""Gymnasium adapters: any task-settable env, in any codebase, taught by a TeachMyAgent teacher.

    from protocol import TeacherClient
    from protocol.gym import TeacherWrapper

    with TeacherClient("my-run", connect="tcp/127.0.0.1:7447") as client:
        client.wait_until_ready(10)
        client.create("alp_gmm", "stump_tracks", "low", seed=0)
        env = TeacherWrapper(gymnasium.make("tma/StumpTracks-v0"), client)
        obs, info = env.reset()       # asks the teacher for a task and sets it
        ...                           # a step that ends the episode reports it to the teacher

* At each ``reset`` the wrapper samples a task and sets it: with the env's ``set_task(task.named)``
  when it has one (``task_via="auto"`` or ``"set_task"``), else through
  ``reset(options={"task": task.named})`` (``task_via="options"``).
* When a step terminates or truncates the episode it reports the episode to the teacher: the sum
  of the raw rewards, ``info["success"]`` when the env provides it (else the daemon's rule: return
  > 230) and the length. ``info`` of that step gains ``teacher_task_id`` and ``teacher_return``.
* An episode abandoned by an early ``reset`` is not reported (its task stays pending at the daemon).
* ``client`` is a ``protocol.TeacherClient`` or an in-process object with the same methods
  (``teacher_service.local.LocalTeacher``). A client is not thread-safe: share one only between
  envs stepped in one thread (``TeacherVectorEnv``, Stable-Baselines3's ``DummyVecEnv``).

``TeacherVectorEnv`` is the vectorised variant: a gymnasium ``SyncVectorEnv`` of wrapped envs that
share one client; each sub-env gets its own task at each of its (auto)resets. With
Stable-Baselines3, build ``DummyVecEnv([lambda: TeacherWrapper(make_env(), client)] * n)`` instead.
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

import gymnasium

from .task import Task

TASK_VIA = ("auto", "set_task", "options")


class TeacherWrapper(gymnasium.Wrapper):
    def __init__(self, env: gymnasium.Env, client: Any, *, task_via: str = "auto"):
        super().__init__(env)
        if task_via not in TASK_VIA:
            raise ValueError(f"task_via must be one of {TASK_VIA}, got {task_via!r}")
        if task_via == "auto":
            task_via = "set_task" if callable(_find_attr(env, "set_task")) else "options"
        self.client = client
        self.task_via = task_via
        self.task: Task | None = None
        self.episodes_reported = 0
        self._return = 0.0
        self._length = 0
        self._running = False

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        self.task = self.client.sample_task()
        options = dict(options or {})
        if self.task_via == "set_task":
            _find_attr(self.env, "set_task")(self.task.named)
        else:
            options["task"] = self.task.named
        obs, info = self.env.reset(seed=seed, options=options or None)
        self._return, self._length, self._running = 0.0, 0, True
        return obs, {**info, "teacher_task_id": self.task.id}

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._return += float(reward)
        self._length += 1
        if (terminated or truncated) and self._running:
            assert self.task is not None
            success = info.get("success")
            self.client.report_episode(self.task, self._return, success=None if success is None else bool(success),
                                       length=self._length)
            self._running = False
            self.episodes_reported += 1
            info = {**info, "teacher_task_id": self.task.id, "teacher_return": self._return}
        return obs, reward, terminated, truncated, info


class TeacherVectorEnv(gymnasium.vector.SyncVectorEnv):
    """``len(env_fns)`` envs stepped in this process, one teacher client for all of them."""

    def __init__(self, env_fns: Sequence[Callable[[], gymnasium.Env]], client: Any, *, task_via: str = "auto",
                 **vector_kwargs: Any):
        self.client = client
        super().__init__([_wrapped(fn, client, task_via) for fn in env_fns], **vector_kwargs)

    @property
    def episodes_reported(self) -> int:
        return sum(env.episodes_reported for env in self.envs)  # type: ignore[attr-defined]


def _wrapped(fn: Callable[[], gymnasium.Env], client: Any, task_via: str) -> Callable[[], TeacherWrapper]:
    return lambda: TeacherWrapper(fn(), client, task_via=task_via)


def _find_attr(env: gymnasium.Env, name: str) -> Any:
    """An attribute of the env or of any env it wraps, or None."""
    try:
        return env.get_wrapper_attr(name)
    except AttributeError:
        return None


__all__ = ["TeacherWrapper", "TeacherVectorEnv"]
