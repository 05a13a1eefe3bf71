"""Observation/action sizes per body, body specs and the builder's spawn pose."""

import math

import numpy as np
import pytest

from env_service.bodies import BODIES, get_body
from env_service.bodies.builder import spawn_poses
from env_service.bodies.spec import BodySpec, JointSpec, PartSpec, box
from env_service.constants import TERRAIN_HEIGHT
from env_service.stump_tracks import StumpTracksEnv

# (observations, actions) from REFERENCE.md "Embodiments".
EXPECTED_SIZES = {
    "classic_bipedal": (24, 4),
    "small_bipedal": (24, 4),
    "big_quadru": (34, 8),
    "spider": (42, 12),
    "millipede": (54, 16),
    "wheel": (34, 8),
    "profile_chimpanzee": (50, 14),
    "amphibious_bipedal": (24, 4),
}


def test_catalogue_lists_every_expected_body():
    assert set(BODIES) == set(EXPECTED_SIZES)


@pytest.mark.parametrize("body", sorted(EXPECTED_SIZES))
def test_spaces_match_reference_sizes(body):
    n_obs, n_act = EXPECTED_SIZES[body]
    env = StumpTracksEnv(body=body)
    assert env.observation_space.shape == (n_obs,)
    assert env.action_space.shape == (n_act,)
    assert env.action_space.dtype == np.float32
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    obs, info = env.reset(seed=0)
    assert obs.shape == (n_obs,) and obs.dtype == np.float32
    assert env.observation_space.contains(obs)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert obs.shape == (n_obs,) and isinstance(reward, float)
    assert np.all(obs[-10:] >= 0) and np.all(obs[-10:] <= 1)


@pytest.mark.parametrize("body", sorted(EXPECTED_SIZES))
def test_spawn_pose_satisfies_joints_and_stands_on_ground(body):
    env = StumpTracksEnv(body=body)
    env.reset(seed=0)
    walker = env.walker
    # Rebuild the pose analytically and compare with what the builder put in the space.
    spec = walker.spec
    poses = spawn_poses(spec)
    for j in spec.joints:
        pa = poses[j.parent]
        pc = poses[j.child]
        wa = _to_world(pa, j.parent_anchor)
        wc = _to_world(pc, j.child_anchor)
        assert math.dist(wa, wc) < 1e-9
    lowest = min(
        _to_world(poses[p.name], v)[1] for p in spec.parts for poly in p.polygons for v in poly
    )
    highest = max(
        _to_world(poses[p.name], v)[1] for p in spec.parts for poly in p.polygons for v in poly
    )
    assert highest - lowest > 0.5
    # After the settling step, the lowest body point is about on the ground.
    ys = [b.local_to_world(v).y for p in spec.parts for b in [walker.bodies[p.name]]
          for poly in p.polygons for v in poly]
    assert abs(min(ys) - TERRAIN_HEIGHT) < 0.05


def _to_world(pose, v):
    x, y, a = pose
    c, s = math.cos(a), math.sin(a)
    return (x + c * v[0] - s * v[1], y + s * v[0] + c * v[1])


def test_unknown_body_lists_known_ones():
    with pytest.raises(ValueError) as e:
        StumpTracksEnv(body="octopus")
    for name in EXPECTED_SIZES:
        assert name in str(e.value)
    with pytest.raises(ValueError):
        get_body(None)


def test_classic_bipedal_matches_reference_joints():
    spec = get_body("classic_bipedal")
    hips = [j for j in spec.motors if j.name.endswith("hip")]
    knees = [j for j in spec.motors if j.name.endswith("knee")]
    assert [j.name for j in spec.motors] == ["left_hip", "left_knee", "right_hip", "right_knee"]
    for j in hips:
        assert j.limits == (-0.8, 1.1) and j.motor.speed == 4 and j.motor.torque == 80
    for j in knees:
        assert j.limits == (-1.6, -0.1) and j.motor.speed == 6 and j.motor.torque == 80
        assert j.obs_angle_offset == 1.0 and j.contact_part is not None
    assert spec.part("hull").density == 5.0 and spec.part("left_upper").density == 1.0


def test_spec_validation_rejects_malformed_trees():
    hull = PartSpec("hull", (box(1, 1),), density=5.0, critical=True)
    leg = PartSpec("leg", (box(0.1, 1),), density=1.0)
    ok = BodySpec("ok", (hull, leg), (JointSpec("hip", "hull", "leg", (0, 0), (0, 0.5)),), "hull")
    ok.validate()
    with pytest.raises(ValueError, match="not connected"):
        BodySpec("x", (hull, leg), (), "hull").validate()
    with pytest.raises(ValueError, match="not placed"):
        BodySpec("x", (hull, leg), (JointSpec("j", "leg", "hull", (0, 0), (0, 0)),),
                 "hull").validate()
    with pytest.raises(ValueError, match="outside its limits"):
        BodySpec("x", (hull, leg), (JointSpec("j", "hull", "leg", (0, 0), (0, 0),
                                              init_angle=1.0, limits=(-0.5, 0.5)),),
                 "hull").validate()
    with pytest.raises(ValueError, match="head"):
        BodySpec("x", (hull, leg), ok.joints, "nose").validate()
