"""Videos of a policy on one task: roll the env out with rgb_array frames and write a GIF or MP4.

``record(...)`` returns ``steps + 1`` frames (the reset frame, then one per step); an episode that
ends early is reset and the video goes on, so the frame count never depends on the policy.  Each
frame carries a small caption (step, return) so that no two frames are identical, which also keeps
PIL's GIF writer from merging frames.  GIF needs only PIL; MP4 needs imageio with imageio-ffmpeg.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

import numpy as np
from PIL import Image, ImageDraw

from env_service.constants import FPS
from protocol.name_value import parse_name_values

POLICIES = ("random", "zero", "heuristic")
ENVS = ("stump_tracks", "parkour")


def make_env(env: str, body: str, **kwargs):
    """A Stump Tracks or Parkour env by name (ValueError for another name)."""
    if env == "stump_tracks":
        from env_service.stump_tracks import StumpTracksEnv

        return StumpTracksEnv(body=body, **kwargs)
    if env == "parkour":
        from env_service.parkour.env import ParkourEnv

        return ParkourEnv(body=body, **kwargs)
    raise ValueError(f"unknown env {env!r}; choose one of {', '.join(ENVS)}")


def make_policy(name: str, env, seed: int = 0) -> Callable[[np.ndarray], np.ndarray]:
    """A policy by name: uniform random actions, zeros, or the scripted gait (classic_bipedal only).

    On Parkour the gait reads the Stump Tracks part of the observation (it ignores the water, death
    and lidar-type values) and climbers get no heuristic."""
    if name == "random":
        rng = np.random.default_rng(seed)
        low, high = env.action_space.low, env.action_space.high
        return lambda obs: rng.uniform(low, high).astype(np.float32)
    if name == "zero":
        zeros = np.zeros(env.action_space.shape, dtype=np.float32)
        return lambda obs: zeros
    if name == "heuristic":
        from env_service.scripted_gait import ScriptedGait

        if env.body_spec.name != "classic_bipedal":
            raise ValueError("the heuristic policy (scripted gait) exists only for classic_bipedal")
        if env.observation_space.shape[0] == env.body_spec.obs_size:
            return ScriptedGait()
        return StumpTracksView(ScriptedGait())
    raise ValueError(f"unknown policy {name!r}; choose one of {', '.join(POLICIES)}")


def _caption(frame: np.ndarray, text: str) -> Image.Image:
    img = Image.fromarray(frame)
    ImageDraw.Draw(img).text((8, 6), text, fill=(20, 20, 20))
    return img


class StumpTracksView:
    """Feeds a Stump Tracks walker policy the matching part of a Parkour walker observation."""

    def __init__(self, policy):
        self.policy = policy

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        n_joint = len(obs) - 26  # 6 head values before the joints, 10 lidar fractions and 10 types after
        return self.policy(np.concatenate([obs[:4], obs[6:6 + n_joint + 10]]))

    def reset(self) -> None:
        if hasattr(self.policy, "reset"):
            self.policy.reset()


def record(body: str = "classic_bipedal", task: dict[str, float] | None = None, steps: int = 300,
           policy: str = "random", seed: int = 0, max_episode_steps: int | None = None,
           env: str = "stump_tracks") -> list[Image.Image]:
    if steps < 0:
        raise ValueError("steps must be >= 0")
    env = make_env(env, body, render_mode="rgb_array",
                   **({} if max_episode_steps is None else {"max_episode_steps": max_episode_steps}))
    act = make_policy(policy, env, seed)
    obs, _ = env.reset(seed=seed, options={"task": task} if task else None)
    frames = [_caption(env.render(), f"step 0  return 0.0  {policy}")]
    episode_return, episode = 0.0, 1
    for t in range(1, steps + 1):
        obs, reward, terminated, truncated, info = env.step(act(obs))
        episode_return += reward
        frames.append(_caption(env.render(), f"episode {episode}  step {info['steps']}  return {episode_return:.1f}"))
        if terminated or truncated:
            obs, _ = env.reset()
            episode_return, episode = 0.0, episode + 1
            if hasattr(act, "reset"):
                act.reset()
    env.close()
    return frames


def write(frames: list[Image.Image], out: str | Path, fps: int = FPS) -> Path:
    """Write ``frames`` as a GIF (PIL) or an MP4 (imageio + imageio-ffmpeg), chosen by the suffix."""
    out = Path(out)
    if not frames:
        raise ValueError("no frames to write")
    out.parent.mkdir(parents=True, exist_ok=True)
    suffix = out.suffix.lower()
    if suffix == ".gif":
        duration = max(20, round(1000 / fps))  # GIF delays are in 10 ms units; viewers clamp below 20 ms
        frames[0].save(out, save_all=True, append_images=frames[1:], duration=duration, loop=0)
    elif suffix == ".mp4":
        try:
            import imageio.v2 as imageio  # type: ignore[import-not-found]
        except ImportError:
            raise RuntimeError("MP4 needs imageio and imageio-ffmpeg (pip install imageio imageio-ffmpeg); "
                               "write a .gif instead") from None
        with imageio.get_writer(out, fps=fps) as writer:
            for frame in frames:
                writer.append_data(np.asarray(frame))
    else:
        raise ValueError(f"unsupported video format {suffix!r}: use .gif or .mp4")
    return out


def parse_task(text: str | None) -> dict[str, Any] | None:
    """``"stump_height=1.0,obstacle_spacing=2.0"`` -> {"stump_height": 1.0, "obstacle_spacing": 2.0}."""
    if not text:
        return None
    return parse_name_values(text.split(","), "--task", float)
