"""Train Stable-Baselines3 PPO on Stump Tracks with a TeachMyAgent teacher daemon over zenoh.

A foreign codebase needs no change to use a teacher: each env is wrapped in
``protocol.gym.TeacherWrapper``, which asks the daemon for a task at every reset and reports every
finished episode (raw return, ``info["success"]``, length). SB3 normalises observations and rewards
outside the wrappers (``VecNormalize``), so the teacher always sees raw returns.

    tma teacher serve --ephemeral &                      # a daemon on tcp/127.0.0.1:7447
    python examples/sb3_ppo_with_teacher.py --teacher alp_gmm --steps 200000

Options: ``--connect`` / ``--namespace`` (where the daemon is), ``--curriculum`` (created with
``--teacher`` / ``--ek`` / ``--seed`` when absent, attached otherwise), ``--n-envs`` (envs; with
``--vec-env dummy``, the default, stepped in this process and sharing one client; with ``--vec-env
subproc``, each in a ``SubprocVecEnv`` worker with a client of its own, built by
``TeacherWrapper.factory``), ``--max-episode-steps`` (shorter episodes for a quick try),
``--n-steps`` / ``--batch-size`` / ``--hidden`` (PPO sizes; the defaults follow the paper: 2000 steps
per update in all, minibatches of 1000, 5 epochs, 400/300 networks). Needs ``stable-baselines3``
(in the project's ``test`` extra). The last line printed is JSON: steps, the episodes the wrappers
reported, the episodes the daemon counted for the curriculum, and the tasks released at the end
(episodes cut by the end of training).
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time
import uuid


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447")
    parser.add_argument("--namespace", default=None)
    parser.add_argument("--curriculum", default=None, help="default: sb3-ppo-<teacher>-<seed>")
    parser.add_argument("--teacher", default="alp_gmm")
    parser.add_argument("--ek", default="low", choices=("none", "low", "high"))
    parser.add_argument("--steps", type=int, default=200_000)
    parser.add_argument("--n-envs", type=int, default=2)
    parser.add_argument("--vec-env", choices=("dummy", "subproc"), default="dummy",
                        help="step the envs in this process (dummy) or in worker processes (subproc)")
    parser.add_argument("--n-steps", type=int, default=None, help="steps per env per update (default 2000 / n-envs)")
    parser.add_argument("--batch-size", type=int, default=1000)
    parser.add_argument("--hidden", type=int, nargs="+", default=[400, 300])
    parser.add_argument("--max-episode-steps", type=int, default=None)
    parser.add_argument("--body", default="classic_bipedal")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args(argv)

    import gymnasium
    import numpy as np
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

    import env_service
    from protocol import TeacherClient
    from protocol.gym import TeacherWrapper

    curriculum = args.curriculum or f"sb3-ppo-{args.teacher}-{args.seed}"
    env_kwargs = {"body": args.body, "disable_env_checker": True}
    if args.max_episode_steps:
        env_kwargs["max_episode_steps"] = args.max_episode_steps

    with TeacherClient(curriculum, connect=args.connect, namespace=args.namespace,
                       client_id=f"sb3-{uuid.uuid4().hex[:8]}") as client:
        client.wait_until_ready(30)
        client.create(args.teacher, "stump_tracks", args.ek, seed=args.seed)
        before = client.stats()

        wrappers: list[TeacherWrapper] = []
        if args.vec_env == "subproc":
            # Each worker opens its own client: the thunk and env_fn must be picklable, and the workers
            # spawned (a process forked after zenoh opened a session hangs).
            env_fn = functools.partial(gymnasium.make, f"env_service:{env_service.ENV_ID}", **env_kwargs)
            thunk = TeacherWrapper.factory(env_fn, curriculum, connect=args.connect, namespace=args.namespace,
                                           client_prefix="sb3")
            base = SubprocVecEnv([thunk] * args.n_envs, start_method="spawn")
        else:
            def make_env() -> TeacherWrapper:
                env = TeacherWrapper(gymnasium.make(env_service.ENV_ID, **env_kwargs), client)
                wrappers.append(env)
                return env
            base = DummyVecEnv([make_env] * args.n_envs)

        class CountEpisodes(BaseCallback):
            """Episodes that finished (each one reported by its env's wrapper)."""
            episodes = 0

            def _on_step(self) -> bool:
                self.episodes += int(np.sum(self.locals["dones"]))
                return True

        counter = CountEpisodes()
        venv = VecNormalize(base, gamma=0.99)
        n_steps = args.n_steps or max(1, 2000 // args.n_envs)
        model = PPO("MlpPolicy", venv, n_steps=n_steps, batch_size=args.batch_size, n_epochs=5, learning_rate=3e-4,
                    gamma=0.99, gae_lambda=0.95, clip_range=0.2, ent_coef=0.0, vf_coef=0.5, max_grad_norm=0.5,
                    policy_kwargs={"net_arch": list(args.hidden)}, seed=args.seed, device=args.device, verbose=0)
        start = time.perf_counter()
        model.learn(total_timesteps=args.steps, callback=counter)
        seconds = time.perf_counter() - start
        venv.close()  # releases the tasks of the episodes still running (subproc: flushes the workers' clients)
        client.flush()
        reported = sum(w.episodes_reported for w in wrappers) if wrappers else counter.episodes
        after = client.stats()
        result = {"curriculum": curriculum, "vec_env": args.vec_env, "steps": int(model.num_timesteps),
                  "seconds": round(seconds, 2), "episodes_finished": counter.episodes, "episodes_reported": reported,
                  "daemon_episodes": after["episodes"] - before["episodes"],
                  "released": after["released"] - before["released"]}
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
