"""Training env-steps/s of our SAC student on Stump Tracks, against Stable-Baselines3's SAC.

    python -m perf.student_sac [--warmup 1000] [--steps 3000] [--threads 1] [--rounds 1]

Both students train on Stump Tracks (classic bipedal) with tasks from the same teacher daemon
(teacher "random", started on a free loopback port, ephemeral), in this process, with the paper's
hyperparameters: 400/300 ReLU networks, batch 1000, one gradient step every 10 env steps, lr 1e-3,
entropy coefficient 0.005 fixed, gamma 0.99, polyak 0.995 (SB3: tau 0.005), 2M buffer. Only the
warm-up is shortened: ``--warmup`` uniform-random steps, after which gradient steps start. The
measured window is the ``--steps`` steps after the warm-up.

* ours: ``student_service.train.Trainer`` (the real loop: a ``TeacherClient`` sample per reset and
  a report per episode) with ``SACAgent``; time split from the loop's own timers (env step, policy
  forward, learning = buffer insert + gradient steps, teacher round trips).
* baseline: SB3 ``SAC("MlpPolicy", net_arch=[400, 300], batch_size=1000, train_freq=10,
  gradient_steps=1, learning_starts=warmup, ent_coef=0.005)`` on a ``DummyVecEnv`` of
  ``protocol.gym.TeacherWrapper``; env and teacher time measured by wrappers, gradient time by
  timing ``model.train``. SB3's SAC uses target Q networks and no V network; ours (SAC v1, the
  paper's) has a V network and its target. Per gradient step ours runs 7 network forwards and 5
  backwards-equivalents, SB3 8 and 6, so the algorithms cost about the same.

With ``--rounds`` > 1 the two alternate (ours, SB3, ours, ...) and the medians are reported. On a
shared machine wall-clock rates swing with other processes' load, so the JSON also gives steps per
CPU second of this process (``cpu_steps_per_s``, ``baseline_cpu_steps_per_s``, ``cpu_ratio``),
which contention affects much less. The last stdout line is JSON with ``steps_per_s``,
``baseline_steps_per_s`` and ``ratio`` (wall clock, medians over rounds).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any

from ._common import cleanup_workdir, emit, start_daemon, stop_daemon, unique_namespace

PAPER = {"hidden_sizes": (400, 300), "lr": 1e-3, "alpha": 0.005, "gamma": 0.99, "polyak": 0.995,
         "batch_size": 1000, "train_every": 10, "buffer_size": 2_000_000}


def make_env():
    import gymnasium

    import env_service
    return gymnasium.make(env_service.ENV_ID, body="classic_bipedal", disable_env_checker=True)


def client_for(daemon, namespace: str, curriculum: str, seed: int):
    from protocol import TeacherClient
    client = TeacherClient(curriculum, connect=daemon.endpoint, namespace=namespace,
                           client_id=f"perf-{uuid.uuid4().hex[:8]}").open()
    client.wait_until_ready(30)
    client.create("random", "stump_tracks", "low", seed=seed)
    return client


def run_ours(daemon, namespace: str, args: argparse.Namespace, workdir: Path, round_index: int) -> dict[str, Any]:
    import json

    from student_service.train import Trainer, TrainConfig, make_student

    env = make_env()
    student = make_student("sac", env.observation_space, env.action_space, seed=args.seed, device="cpu",
                           hyperparameters={**PAPER, "random_steps": args.warmup, "learning_starts": args.warmup})
    env.close()
    client = client_for(daemon, namespace, f"perf-ours-{round_index}", args.seed)
    run_dir = workdir / f"ours-{round_index}"
    total = args.warmup + args.steps
    config = TrainConfig(steps=total, seed=args.seed, eval_every=0, final_eval=False, monitor_every=0,
                         checkpoint_every=0, timing_every=0, progress=False)
    marks: dict[int, tuple[float, float, dict[str, float]]] = {}

    def on_step(trainer: Trainer) -> None:  # time stamps and cumulative timers at the window's ends
        if trainer.step in (args.warmup, total):
            marks[trainer.step] = (time.perf_counter(), time.process_time(), dict(trainer.timers.total))
    trainer = Trainer(student, client, make_env, run_dir, config, on_step=on_step)
    try:
        trainer.run()
    finally:
        client.close()
    (t0, c0, a), (t1, c1, b) = marks[args.warmup], marks[total]
    seconds = t1 - t0
    phase = {k: (b[k] - a[k]) for k in ("env", "act", "learn", "teacher")}
    episodes = sum(1 for line in open(run_dir / "log.jsonl") if json.loads(line)["kind"] == "episode")
    updates = args.steps // PAPER["train_every"]
    return {"steps_per_s": args.steps / seconds, "cpu_steps_per_s": args.steps / (c1 - c0), "seconds": seconds,
            "episodes": episodes,
            "ms_per_step": {k: 1000 * v / args.steps for k, v in phase.items()},
            "other_ms_per_step": 1000 * (seconds - sum(phase.values())) / args.steps,
            "gradient_ms_per_update": 1000 * phase["learn"] / updates}


class _Timed:
    """A seconds counter, shared with the timing wrappers and the timed train call."""

    def __init__(self) -> None:
        self.seconds = 0.0


def run_sb3(daemon, namespace: str, args: argparse.Namespace, round_index: int) -> dict[str, Any]:
    import gymnasium
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv

    from protocol.gym import TeacherWrapper

    env_clock, outer_clock = _Timed(), _Timed()

    class InnerTimer(gymnasium.Wrapper):
        def step(self, action):
            t = time.perf_counter()
            out = self.env.step(action)
            env_clock.seconds += time.perf_counter() - t
            return out

        def reset(self, **kw):
            t = time.perf_counter()
            out = self.env.reset(**kw)
            env_clock.seconds += time.perf_counter() - t
            return out

    class OuterTimer(gymnasium.Wrapper):  # env + teacher round trips
        def step(self, action):
            t = time.perf_counter()
            out = self.env.step(action)
            outer_clock.seconds += time.perf_counter() - t
            return out

        def reset(self, **kw):
            t = time.perf_counter()
            out = self.env.reset(**kw)
            outer_clock.seconds += time.perf_counter() - t
            return out

    client = client_for(daemon, namespace, f"perf-sb3-{round_index}", args.seed)
    venv = DummyVecEnv([lambda: OuterTimer(TeacherWrapper(InnerTimer(make_env()), client))])
    model = SAC("MlpPolicy", venv, learning_rate=PAPER["lr"], buffer_size=PAPER["buffer_size"],
                learning_starts=args.warmup, batch_size=PAPER["batch_size"], tau=1 - PAPER["polyak"],
                gamma=PAPER["gamma"], train_freq=PAPER["train_every"], gradient_steps=1, ent_coef=PAPER["alpha"],
                policy_kwargs={"net_arch": list(PAPER["hidden_sizes"])}, seed=args.seed, device="cpu", verbose=0)
    train_clock = _Timed()
    original_train = model.train

    def timed_train(*a: Any, **kw: Any) -> None:
        t = time.perf_counter()
        original_train(*a, **kw)
        train_clock.seconds += time.perf_counter() - t
    model.train = timed_train  # type: ignore[method-assign]
    marks: dict[str, tuple[float, float, float, float, float]] = {}

    class Marks(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps in (args.warmup, args.warmup + args.steps):
                key = "start" if self.num_timesteps == args.warmup else "end"
                marks[key] = (time.perf_counter(), time.process_time(), env_clock.seconds, outer_clock.seconds,
                              train_clock.seconds)
            return True
    try:
        model.learn(total_timesteps=args.warmup + args.steps, callback=Marks())
        # SB3 trains after the callback of the step that completes a train_freq block: the window
        # ends after the last train call, so it holds exactly steps / 10 gradient steps.
        t_end, cpu_end = time.perf_counter(), time.process_time()
    finally:
        venv.close()
        client.close()
    (t0, c0, e0, o0, g0), (_, _, e1, o1, _) = marks["start"], marks["end"]
    g1 = train_clock.seconds
    seconds = t_end - t0
    env_s, teacher_s, train_s = e1 - e0, (o1 - o0) - (e1 - e0), g1 - g0
    updates = args.steps // PAPER["train_every"]
    return {"steps_per_s": args.steps / seconds, "cpu_steps_per_s": args.steps / (cpu_end - c0), "seconds": seconds,
            "ms_per_step": {"env": 1000 * env_s / args.steps, "teacher": 1000 * teacher_s / args.steps,
                            "learn": 1000 * train_s / args.steps},
            "other_ms_per_step": 1000 * (seconds - env_s - teacher_s - train_s) / args.steps,
            "gradient_ms_per_update": 1000 * train_s / updates}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--warmup", type=int, default=1000, help="uniform-action steps before training starts")
    parser.add_argument("--steps", type=int, default=3000, help="measured training steps after the warm-up")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (both students)")
    parser.add_argument("--rounds", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--keep", action="store_true", help="keep the run dirs and daemon log")
    args = parser.parse_args(argv)
    if args.steps % PAPER["train_every"] or args.warmup % PAPER["train_every"]:
        parser.error("--warmup and --steps must be multiples of 10")

    import torch
    torch.set_num_threads(args.threads)

    workdir = Path(tempfile.mkdtemp(prefix="perf-student-sac-"))
    namespace = unique_namespace("sac")
    daemon, failed = None, True
    ours, sb3 = [], []
    try:
        daemon = start_daemon(None, namespace, workdir / "daemon.log")
        for r in range(args.rounds):
            ours.append(run_ours(daemon, namespace, args, workdir, r))
            print(f"round {r}: ours {ours[-1]['steps_per_s']:.1f} steps/s "
                  f"({ours[-1]['cpu_steps_per_s']:.1f} per CPU second)", flush=True)
            sb3.append(run_sb3(daemon, namespace, args, r))
            print(f"round {r}: sb3  {sb3[-1]['steps_per_s']:.1f} steps/s "
                  f"({sb3[-1]['cpu_steps_per_s']:.1f} per CPU second)", flush=True)
        failed = False
    finally:
        stop_daemon(daemon)
        cleanup_workdir(workdir, args.keep, failed)

    def median(runs: list[dict[str, Any]], *path: str) -> float:
        values = []
        for run in runs:
            v: Any = run
            for p in path:
                v = v[p]
            values.append(v)
        return round(statistics.median(values), 3)

    ours_sps, sb3_sps = median(ours, "steps_per_s"), median(sb3, "steps_per_s")
    result = {
        "env": "stump_tracks/classic_bipedal", "teacher": "random (daemon over zenoh)", "threads": args.threads,
        "warmup_steps": args.warmup, "measured_steps": args.steps, "rounds": args.rounds,
        "ours_ms_per_step": {k: median(ours, "ms_per_step", k) for k in ours[0]["ms_per_step"]},
        "ours_other_ms_per_step": median(ours, "other_ms_per_step"),
        "ours_gradient_ms_per_update": median(ours, "gradient_ms_per_update"),
        "sb3_ms_per_step": {k: median(sb3, "ms_per_step", k) for k in sb3[0]["ms_per_step"]},
        "sb3_other_ms_per_step": median(sb3, "other_ms_per_step"),
        "sb3_gradient_ms_per_update": median(sb3, "gradient_ms_per_update"),
        "cpu_steps_per_s": median(ours, "cpu_steps_per_s"), "baseline_cpu_steps_per_s": median(sb3, "cpu_steps_per_s"),
        "cpu_ratio": round(median(ours, "cpu_steps_per_s") / median(sb3, "cpu_steps_per_s"), 3),
        "steps_per_s": ours_sps, "baseline_steps_per_s": sb3_sps, "ratio": round(ours_sps / sb3_sps, 3),
    }
    emit(result)
    return result


if __name__ == "__main__":
    main()
