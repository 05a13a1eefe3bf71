"""A scripted walking gait for classic_bipedal: the reference policy of the Stump Tracks calibration.

``ScriptedGait()`` is a stateful policy: call it with a 24-value classic_bipedal observation to get
4 actions in [-1, 1], and call ``reset()`` at the start of every episode. ``run_episode(env, seed,
task)`` plays one episode on a classic_bipedal StumpTracksEnv and returns its summary (return,
steps, x, terminated, truncated, success, fell). ``GaitParams`` holds every gain and target
(:data:`DEFAULT` is the tuned set); keyword overrides replace single fields. The gait is tuned for
flat ground, by a (1+8) evolution strategy on 12 flat Stump Tracks seeds and 6 flat Parkour tracks
with Box2D's continuous collision on: on stump-free tracks it finishes with a successful return
19, 20 and 19 of seeds 0-19 at obstacle spacings 0, 3 and 6 (spacing 0 leaves the smallest
bumps), and all 10 flat Parkour seeds; the same gait in the original TeachMyAgent (pybox2d)
finishes 24 of 24 flat Stump Tracks seeds (the former tuning, made without continuous collision,
finished 5 of 12 there). It never learned to clear an obstacle.

The policy is a three-phase state machine over the legs' roles (one swings, the other stands),
with PD control of joint-angle targets read from the observation:

    SWING  swing hip -> far forward, swing knee tucked; the stance knee bends gradually, which puts
           the stance foot behind the hips so the body tips forward.  Ends when the stance hip has
           rotated behind ``behind`` (the body has passed over the foot) and the swing thigh is
           forward of ``min_swing``.
    REACH  swing hip -> landing angle (pushed further forward when the walker is faster than
           ``v_ref``: foot placement slows it), swing knee opens to the landing bend.  Ends when the
           swing foot touches the ground.
    PUSH   the rear (old stance) knee extends and pushes off; the new stance knee holds its landing
           bend.  Ends when the rear knee is nearly straight or the walker is fast; the legs swap.

Always on: both hips level the hull (pitch and pitch rate, with a nose-up target when faster than
``v_ref``), both knees damp the hull's vertical speed, and the result is scaled and clipped to
[-1, 1].  An episode starts with the stance knee bent (``start_knee``): from a straight knee the
gait goes straight to REACH and stalls.  Same ideas as Gymnasium's BipedalWalker heuristic (state
machine, PD targets, hull-level feedback); the phases, the speed regulation and all numbers here
are our own.

Stump limit (the calibration heuristic of the benchmark).  Stumps taller than about 3 (mean height in
TERRAIN_STEP units, i.e. about 1.4 m) are impassable for classic_bipedal: standing on a straight leg
its hips are 2.27 m above the ground (two 1.13 m segments), and with the hip at its forward limit
(1.1 rad) and the knee at its straightest (-0.1 rad) the foot rises to about 2.27 - 1.13 cos(1.1)
- 1.13 cos(1.0) = 1.14 m, below a 1.4 m stump top; with the knee tucked for clearance it rises even
less.  A walker can therefore neither step over nor onto such a stump and the hull meets it first.
``python -m benchmark.calibration`` draws this gait's return over the 100-task test grid.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

SWING, REACH, PUSH = 0, 1, 2


@dataclass(frozen=True)
class GaitParams:
    """Joint angles in radians (knee angles are the joint's own, not the observation's +1 offset);
    speeds ``vmax`` and ``v_ref`` in the observation's horizontal-velocity units (0.12 x m/s)."""

    hip_swing: float = 0.953
    knee_tuck: float = -1.607
    knee_land: float = -0.977
    hip_land: float = 0.061
    behind: float = -0.1
    knee_push: float = -0.111
    push_done: float = -0.104
    vmax: float = 0.199
    ramp: float = 0.01
    kp_hip: float = 0.927
    kd_hip: float = 0.315
    kp_knee: float = 3.488
    kd_knee: float = 0.131
    k_pitch: float = 1.292
    k_omega: float = 0.995
    k_vy: float = 8.049
    start_knee: float = -0.723
    min_swing: float = 0.0
    scale: float = 0.595
    v_ref: float = 0.635
    k_place: float = 0.098
    k_lean: float = 0.093


DEFAULT = GaitParams()


class ScriptedGait:
    """Stateful policy for classic_bipedal; call :meth:`reset` at the start of every episode."""

    OBS_SIZE = 24

    def __init__(self, params: GaitParams = DEFAULT, **overrides: float):
        self.params = replace(params, **overrides) if overrides else params
        self.reset()

    def reset(self) -> None:
        self.swing = 0
        self.phase = SWING
        self.stance_knee = self.params.start_knee

    def __call__(self, obs) -> np.ndarray:
        p = self.params
        o = np.asarray(obs, dtype=np.float64)
        if o.shape != (self.OBS_SIZE,):
            raise ValueError(f"the scripted gait drives classic_bipedal: expected {self.OBS_SIZE} observations, "
                             f"got shape {o.shape}")
        hull_angle, hull_rate, vx, vy = o[0], o[1], o[2], o[3]
        hip, hip_speed = (o[4], o[9]), (o[5], o[10])
        knee, knee_speed = (o[6] - 1.0, o[11] - 1.0), (o[7], o[12])
        contact = (o[8] > 0.5, o[13] > 0.5)
        s, t = self.swing, 1 - self.swing
        hip_target: list[float | None] = [None, None]
        knee_target: list[float | None] = [None, None]
        too_fast = max(0.0, vx - p.v_ref)

        # The phases fall through: one call may run several when their exit conditions already hold.
        if self.phase == SWING:
            hip_target[s], knee_target[s] = p.hip_swing, p.knee_tuck
            rate = p.ramp * (2.0 if vx > p.vmax else 1.0)
            self.stance_knee = max(self.stance_knee - rate, p.knee_land)
            knee_target[t] = self.stance_knee
            if hip[t] < p.behind and hip[s] > p.min_swing:
                self.phase = REACH
        if self.phase == REACH:
            hip_target[s] = p.hip_land + p.k_place * too_fast
            knee_target[s], knee_target[t] = p.knee_land, self.stance_knee
            if contact[s]:
                self.phase = PUSH
                self.stance_knee = max(knee[s], p.knee_land)
        if self.phase == PUSH:
            knee_target[s], knee_target[t] = self.stance_knee, p.knee_push
            if knee[t] > p.push_done or vx > 1.2 * p.vmax:
                self.phase, self.swing = SWING, t

        action = np.zeros(4)
        level = p.k_pitch * (hull_angle - p.k_lean * too_fast) + p.k_omega * hull_rate
        for leg in (0, 1):
            if hip_target[leg] is not None:
                action[2 * leg] = p.kp_hip * (hip_target[leg] - hip[leg]) - p.kd_hip * hip_speed[leg]
            if knee_target[leg] is not None:
                action[2 * leg + 1] = p.kp_knee * (knee_target[leg] - knee[leg]) - p.kd_knee * knee_speed[leg]
            action[2 * leg] += level
            action[2 * leg + 1] -= p.k_vy * vy
        return np.clip(p.scale * action, -1.0, 1.0).astype(np.float32)


def run_episode(env, seed: int | None = None, task: dict | None = None, gait: ScriptedGait | None = None) -> dict:
    """One episode of the gait on ``env`` (a classic_bipedal StumpTracksEnv); returns its summary."""
    gait = gait or ScriptedGait()
    gait.reset()
    obs, info = env.reset(seed=seed, options={"task": task} if task else None)
    episodic_return, terminated, truncated = 0.0, False, False
    while not (terminated or truncated):
        obs, reward, terminated, truncated, info = env.step(gait(obs))
        episodic_return += reward
    return {"return": episodic_return, "steps": info["steps"], "x": info["x"], "terminated": terminated,
            "truncated": truncated, "success": bool(info["success"]), "fell": terminated and reward == -100.0}


__all__ = ["GaitParams", "DEFAULT", "ScriptedGait", "run_episode"]
