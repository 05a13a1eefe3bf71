"""PPO in CleanRL's single-file style on Stump Tracks, with its tasks chosen by a TeachMyAgent teacher daemon.

The envs step in worker processes (gymnasium's ``AsyncVectorEnv``). Each worker builds its env with
``protocol.gym.TeacherWrapper.factory``: a picklable thunk that opens the worker's own teacher client,
asks the daemon for a task at every reset and reports every finished episode with its raw return.
Observation and reward normalisation happen in this process, on the vector env, so the teacher
always sees raw returns. Closing the envs releases the tasks of the episodes still running.

    tma teacher serve --ephemeral &                   # a daemon on tcp/127.0.0.1:7447
    python examples/cleanrl_ppo_with_teacher.py --teacher alp_gmm --total-timesteps 1000000

Needs torch (the project's ``torch`` extra) and the ``env`` extra. The last line printed is JSON:
the steps, the episodes this script saw finish, the episodes the daemon counted for the
curriculum meanwhile, and the tasks released at the end.
"""

from __future__ import annotations

import argparse
import functools
import json
import random
import time

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
import torch.optim as optim
from torch.distributions.normal import Normal

from protocol import TeacherClient
from protocol.gym import TeacherWrapper


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    # where the teacher is, and which curriculum
    p.add_argument("--connect", default="tcp/127.0.0.1:7447", help="the teacher daemon's zenoh endpoint")
    p.add_argument("--namespace", default=None, help="the daemon's zenoh namespace")
    p.add_argument("--curriculum", default=None, help="created if absent (default: cleanrl-ppo-<teacher>-<seed>)")
    p.add_argument("--teacher", default="alp_gmm", help="see `tma teacher list`")
    p.add_argument("--ek", default="low", choices=("none", "low", "high"), help="the teacher's expert knowledge")
    # the environment
    p.add_argument("--body", default="classic_bipedal", help="see `tma env bodies`")
    p.add_argument("--max-episode-steps", type=int, default=None, help="shorter episodes (default 2000)")
    p.add_argument("--num-envs", type=int, default=4, help="envs, each in its own worker process")
    # the run
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--torch-deterministic", action=argparse.BooleanOptionalAction, default=True)
    p.add_argument("--cuda", action=argparse.BooleanOptionalAction, default=True, help="use CUDA when available")
    p.add_argument("--total-timesteps", type=int, default=1_000_000)
    # PPO
    p.add_argument("--learning-rate", type=float, default=3e-4)
    p.add_argument("--anneal-lr", action=argparse.BooleanOptionalAction, default=True)
    p.add_argument("--num-steps", type=int, default=512, help="steps per env per rollout")
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--gae-lambda", type=float, default=0.95)
    p.add_argument("--num-minibatches", type=int, default=32)
    p.add_argument("--update-epochs", type=int, default=10)
    p.add_argument("--norm-adv", action=argparse.BooleanOptionalAction, default=True)
    p.add_argument("--clip-coef", type=float, default=0.2)
    p.add_argument("--clip-vloss", action=argparse.BooleanOptionalAction, default=True)
    p.add_argument("--ent-coef", type=float, default=0.0)
    p.add_argument("--vf-coef", type=float, default=0.5)
    p.add_argument("--max-grad-norm", type=float, default=0.5)
    p.add_argument("--target-kl", type=float, default=None)
    p.add_argument("--hidden", type=int, default=64, help="units of each of the two hidden layers")
    args = p.parse_args(argv)
    args.batch_size = args.num_envs * args.num_steps
    args.minibatch_size = max(1, args.batch_size // args.num_minibatches)
    args.num_iterations = max(1, args.total_timesteps // args.batch_size)
    args.curriculum = args.curriculum or f"cleanrl-ppo-{args.teacher}-{args.seed}"
    return args


def make_envs(args: argparse.Namespace) -> gym.vector.VectorEnv:
    """``num_envs`` Stump Tracks envs in worker processes, each taught through its own client."""
    env_kwargs = {"body": args.body, "disable_env_checker": True}
    if args.max_episode_steps:
        env_kwargs["max_episode_steps"] = args.max_episode_steps
    # Picklable, so it can travel to the workers: "env_service:" makes gymnasium import the module that
    # registers tma/StumpTracks-v0 in the worker.
    env_fn = functools.partial(gym.make, "env_service:tma/StumpTracks-v0", **env_kwargs)
    thunk = TeacherWrapper.factory(env_fn, args.curriculum, connect=args.connect, namespace=args.namespace,
                                   client_prefix="cleanrl")
    # "spawn": a worker forked after this process opened a zenoh session would hang.
    envs = gym.vector.AsyncVectorEnv([thunk] * args.num_envs, context="spawn")
    envs = gym.wrappers.vector.RecordEpisodeStatistics(envs)  # raw episode returns, for the log
    envs = gym.wrappers.vector.ClipAction(envs)
    envs = gym.wrappers.vector.NormalizeObservation(envs)
    envs = gym.wrappers.vector.TransformObservation(envs, lambda obs: np.clip(obs, -10, 10))
    envs = gym.wrappers.vector.NormalizeReward(envs, gamma=args.gamma)
    envs = gym.wrappers.vector.ClipReward(envs, -10.0, 10.0)
    return envs


def layer_init(layer: nn.Linear, std: float = np.sqrt(2), bias_const: float = 0.0) -> nn.Linear:
    torch.nn.init.orthogonal_(layer.weight, std)
    torch.nn.init.constant_(layer.bias, bias_const)
    return layer


class Agent(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, hidden: int):
        super().__init__()
        self.critic = nn.Sequential(
            layer_init(nn.Linear(obs_dim, hidden)), nn.Tanh(),
            layer_init(nn.Linear(hidden, hidden)), nn.Tanh(),
            layer_init(nn.Linear(hidden, 1), std=1.0),
        )
        self.actor_mean = nn.Sequential(
            layer_init(nn.Linear(obs_dim, hidden)), nn.Tanh(),
            layer_init(nn.Linear(hidden, hidden)), nn.Tanh(),
            layer_init(nn.Linear(hidden, act_dim), std=0.01),
        )
        self.actor_logstd = nn.Parameter(torch.zeros(1, act_dim))

    def get_value(self, x: torch.Tensor) -> torch.Tensor:
        return self.critic(x)

    def get_action_and_value(self, x: torch.Tensor, action: torch.Tensor | None = None):
        action_mean = self.actor_mean(x)
        probs = Normal(action_mean, torch.exp(self.actor_logstd.expand_as(action_mean)))
        if action is None:
            action = probs.sample()
        return action, probs.log_prob(action).sum(1), probs.entropy().sum(1), self.critic(x)


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(argv)
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    torch.backends.cudnn.deterministic = args.torch_deterministic
    device = torch.device("cuda" if torch.cuda.is_available() and args.cuda else "cpu")

    # The curriculum lives in the daemon: create it (or attach to it) before the workers start.
    with TeacherClient(args.curriculum, connect=args.connect, namespace=args.namespace) as teacher:
        teacher.wait_until_ready(30)
        teacher.create(args.teacher, "stump_tracks", args.ek, seed=args.seed)
        before = teacher.stats()

        envs = make_envs(args)
        try:
            obs_dim = int(np.prod(envs.single_observation_space.shape))
            act_dim = int(np.prod(envs.single_action_space.shape))
            agent = Agent(obs_dim, act_dim, args.hidden).to(device)
            optimizer = optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5)

            # rollout storage
            obs = torch.zeros((args.num_steps, args.num_envs, obs_dim), device=device)
            actions = torch.zeros((args.num_steps, args.num_envs, act_dim), device=device)
            logprobs = torch.zeros((args.num_steps, args.num_envs), device=device)
            rewards = torch.zeros((args.num_steps, args.num_envs), device=device)
            dones = torch.zeros((args.num_steps, args.num_envs), device=device)
            values = torch.zeros((args.num_steps, args.num_envs), device=device)
            # gymnasium's vector envs reset a finished env on the step after its last one: that step's
            # action is ignored and its transition is not a real one, so it is left out of the loss.
            valid = torch.zeros((args.num_steps, args.num_envs), device=device)

            global_step, episodes, recent_returns = 0, 0, []
            start_time = time.time()
            next_obs, _ = envs.reset(seed=args.seed)
            next_obs = torch.tensor(next_obs, dtype=torch.float32, device=device)
            next_done = torch.zeros(args.num_envs, device=device)
            autoreset = np.zeros(args.num_envs, dtype=bool)

            for iteration in range(1, args.num_iterations + 1):
                if args.anneal_lr:
                    frac = 1.0 - (iteration - 1.0) / args.num_iterations
                    optimizer.param_groups[0]["lr"] = frac * args.learning_rate

                for step in range(args.num_steps):
                    global_step += args.num_envs
                    obs[step] = next_obs
                    dones[step] = next_done
                    valid[step] = torch.tensor(~autoreset, dtype=torch.float32, device=device)
                    with torch.no_grad():
                        action, logprob, _, value = agent.get_action_and_value(next_obs)
                        values[step] = value.flatten()
                    actions[step] = action
                    logprobs[step] = logprob

                    next_obs, reward, terminations, truncations, infos = envs.step(action.cpu().numpy())
                    autoreset = np.logical_or(terminations, truncations)
                    rewards[step] = torch.tensor(reward, dtype=torch.float32, device=device).view(-1)
                    next_obs = torch.tensor(next_obs, dtype=torch.float32, device=device)
                    next_done = torch.tensor(autoreset, dtype=torch.float32, device=device)
                    if "episode" in infos:  # each finished episode was reported to the teacher by its worker
                        finished = infos["_episode"]
                        episodes += int(finished.sum())
                        recent_returns = (recent_returns + [float(r) for r in infos["episode"]["r"][finished]])[-100:]

                # generalised advantage estimation
                with torch.no_grad():
                    next_value = agent.get_value(next_obs).reshape(1, -1)
                    advantages = torch.zeros_like(rewards)
                    lastgaelam = 0
                    for t in reversed(range(args.num_steps)):
                        if t == args.num_steps - 1:
                            nextnonterminal = 1.0 - next_done
                            nextvalues = next_value
                        else:
                            nextnonterminal = 1.0 - dones[t + 1]
                            nextvalues = values[t + 1]
                        delta = rewards[t] + args.gamma * nextvalues * nextnonterminal - values[t]
                        advantages[t] = lastgaelam = delta + args.gamma * args.gae_lambda * nextnonterminal * lastgaelam
                    returns = advantages + values

                # flatten the batch, keeping only real transitions
                keep = valid.reshape(-1).bool()
                b_obs = obs.reshape((-1, obs_dim))[keep]
                b_actions = actions.reshape((-1, act_dim))[keep]
                b_logprobs = logprobs.reshape(-1)[keep]
                b_advantages = advantages.reshape(-1)[keep]
                b_returns = returns.reshape(-1)[keep]
                b_values = values.reshape(-1)[keep]
                batch_size = int(keep.sum())

                # optimise the policy and value network
                b_inds = np.arange(batch_size)
                clipfracs = []
                for epoch in range(args.update_epochs):
                    np.random.shuffle(b_inds)
                    for start in range(0, batch_size, args.minibatch_size):
                        mb_inds = b_inds[start:start + args.minibatch_size]
                        _, newlogprob, entropy, newvalue = agent.get_action_and_value(b_obs[mb_inds],
                                                                                      b_actions[mb_inds])
                        logratio = newlogprob - b_logprobs[mb_inds]
                        ratio = logratio.exp()
                        with torch.no_grad():
                            approx_kl = ((ratio - 1) - logratio).mean()  # http://joschu.net/blog/kl-approx.html
                            clipfracs.append(((ratio - 1.0).abs() > args.clip_coef).float().mean().item())

                        mb_advantages = b_advantages[mb_inds]
                        if args.norm_adv and len(mb_inds) > 1:
                            mb_advantages = (mb_advantages - mb_advantages.mean()) / (mb_advantages.std() + 1e-8)

                        # clipped policy objective
                        pg_loss1 = -mb_advantages * ratio
                        pg_loss2 = -mb_advantages * torch.clamp(ratio, 1 - args.clip_coef, 1 + args.clip_coef)
                        pg_loss = torch.max(pg_loss1, pg_loss2).mean()

                        # value loss, clipped around the rollout's values
                        newvalue = newvalue.view(-1)
                        if args.clip_vloss:
                            v_loss_unclipped = (newvalue - b_returns[mb_inds]) ** 2
                            v_clipped = b_values[mb_inds] + torch.clamp(newvalue - b_values[mb_inds],
                                                                        -args.clip_coef, args.clip_coef)
                            v_loss_clipped = (v_clipped - b_returns[mb_inds]) ** 2
                            v_loss = 0.5 * torch.max(v_loss_unclipped, v_loss_clipped).mean()
                        else:
                            v_loss = 0.5 * ((newvalue - b_returns[mb_inds]) ** 2).mean()

                        loss = pg_loss - args.ent_coef * entropy.mean() + v_loss * args.vf_coef
                        optimizer.zero_grad()
                        loss.backward()
                        nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                        optimizer.step()
                    if args.target_kl is not None and approx_kl > args.target_kl:
                        break

                y_pred, y_true = b_values.cpu().numpy(), b_returns.cpu().numpy()
                var_y = np.var(y_true)
                explained_var = np.nan if var_y == 0 else 1 - np.var(y_true - y_pred) / var_y
                sps = int(global_step / (time.time() - start_time))
                mean_return = float(np.mean(recent_returns)) if recent_returns else float("nan")
                print(f"iteration {iteration}/{args.num_iterations} step {global_step} SPS {sps} episodes {episodes} "
                      f"return(100) {mean_return:.1f} v_loss {v_loss.item():.3f} pg_loss {pg_loss.item():.4f} "
                      f"approx_kl {approx_kl.item():.4f} clipfrac {np.mean(clipfracs):.3f} "
                      f"explained_var {explained_var:.3f}", flush=True)
        finally:
            # Workers release the tasks of the episodes still running, flush and close their clients.
            envs.close()
        seconds = time.time() - start_time
        after = teacher.stats()

    result = {"curriculum": args.curriculum, "steps": global_step, "seconds": round(seconds, 2),
              "steps_per_second": round(global_step / seconds, 1), "episodes": episodes,
              "daemon_episodes": after["episodes"] - before["episodes"],
              "released": after["released"] - before["released"], "pending": after["pending"],
              "mean_return_last_100": float(np.mean(recent_returns)) if recent_returns else None}
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
