"""Evaluation on a test set: one deterministic episode per test task, all envs in lockstep.

% mastered (REFERENCE.md) is the share of test tasks whose return exceeds 230. Test task ``i`` is
reset with the seed :func:`eval_seed` ``(seed, i)``, the same at every evaluation of a run, so two
evaluations differ only by the policy.
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

import numpy as np


def eval_seed(seed: int, index: int) -> int:
    """The reset seed of test task ``index``: fixed for a run, so evaluations differ only by policy."""
    return 1_000_000 + 1000 * int(seed) + int(index)


def pick_test_tasks(tasks: Sequence[dict[str, float]], k: int | None) -> list[dict[str, float]]:
    if k is None or k >= len(tasks):
        return [dict(t) for t in tasks]
    idx = np.linspace(0, len(tasks) - 1, k).round().astype(int)
    return [dict(tasks[i]) for i in idx]


def evaluate(act_batch: Callable[[np.ndarray], np.ndarray], make_env: Callable[[], Any],
             tasks: Sequence[dict[str, float]], seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Returns and lengths of one deterministic episode per task, all envs stepped in lockstep so
    that the policy runs once per step on a batch."""
    envs = [make_env() for _ in tasks]
    try:
        obs = [env.reset(seed=eval_seed(seed, i), options={"task": dict(task)})[0]
               for i, (env, task) in enumerate(zip(envs, tasks))]
        returns = np.zeros(len(tasks))
        lengths = np.zeros(len(tasks), dtype=np.int64)
        alive = list(range(len(tasks)))
        while alive:
            actions = act_batch(np.stack([obs[i] for i in alive]))
            still = []
            for a, i in zip(actions, alive):
                obs[i], reward, terminated, truncated, _ = envs[i].step(a)
                returns[i] += reward
                lengths[i] += 1
                if not (terminated or truncated):
                    still.append(i)
            alive = still
        return returns, lengths
    finally:
        for env in envs:
            env.close()
