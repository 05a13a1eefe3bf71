"""classic_bipedal as the original builds it in Box2D: hip zero, spawn, skin, lagged contacts."""

import math
from dataclasses import replace

import numpy as np
import pymunk
import pytest

import env_service.bodies.settle as settle
from env_service.bodies import build_walker, get_body
from env_service.bodies.builder import initial_poses
from env_service.constants import CAT_TERRAIN, COLLTYPE_TERRAIN, TERRAIN_HEIGHT
from env_service.stump_tracks import StumpTracksEnv

FLAT = {"stump_height": 0.0, "obstacle_spacing": 6.0}


def _space_with_ground(y=TERRAIN_HEIGHT, gravity=(0.0, -10.0)):
    space = pymunk.Space()
    space.gravity = gravity
    space.iterations = 25
    space.collision_slop = 0.005
    ground = pymunk.Poly(space.static_body, [(-10, 0), (30, 0), (30, y), (-10, y)])
    ground.filter = pymunk.ShapeFilter(categories=CAT_TERRAIN)
    ground.collision_type = COLLTYPE_TERRAIN
    ground.friction = 2.5
    space.add(ground)
    return space


def _consistent(spec):
    """The same body spawned in its joint-consistent pose (no settle)."""
    return replace(spec, parts=tuple(replace(p, spawn_pose=None) for p in spec.parts),
                   spawn_height=None)


def test_hips_count_from_the_legs_starting_tilt():
    spec = get_body("classic_bipedal")
    hips = {j.name: j for j in spec.joints if j.name.endswith("hip")}
    assert hips["left_hip"].reference_angle == pytest.approx(-0.05)
    assert hips["right_hip"].reference_angle == pytest.approx(0.05)
    space = pymunk.Space()
    walker = build_walker(space, _consistent(spec), 5.0, 0.0)
    # Legs at their starting tilt (+-0.05 from the hull): both hips read 0.
    obs = walker.joint_observation()
    assert obs[0] == pytest.approx(0.0, abs=1e-12) and obs[5] == pytest.approx(0.0, abs=1e-12)
    # Real ranges [-0.85, 1.05] (left) and [-0.75, 1.15] (right), widened by the slack.
    slack = spec.limit_slack
    limits = {(c.a, c.b): (c.min, c.max) for c in space.constraints
              if isinstance(c, pymunk.RotaryLimitJoint)}
    hull = walker.bodies["hull"]
    assert limits[(hull, walker.bodies["left_upper"])] == pytest.approx((-0.85 - slack, 1.05 + slack))
    assert limits[(hull, walker.bodies["right_upper"])] == pytest.approx((-0.75 - slack, 1.15 + slack))
    # The knee has no reference angle: limits as written.
    assert limits[(walker.bodies["left_upper"], walker.bodies["left_lower"])] == pytest.approx(
        (-1.6 - slack, -0.1 + slack))


def test_original_spawn_places_the_legs_out_of_joint():
    spec = get_body("classic_bipedal")
    poses = initial_poses(spec)
    p = 1 / 30
    assert poses["left_upper"] == pytest.approx((0.0, -9 * p, -0.05))
    assert poses["right_lower"] == pytest.approx((0.0, -43 * p, 0.05))
    # The hip anchors (8 px below the hull's centre, 17 px above the thigh's) are 16 px apart.
    hip_on_hull = -8 * p
    hip_on_thigh = -9 * p + 17 * p * math.cos(0.05)
    assert hip_on_thigh - hip_on_hull == pytest.approx(16 * p, abs=1e-3)
    assert spec.spawn_height == pytest.approx(68 * p)


def test_stump_tracks_spawn_folds_the_knees_like_box2d():
    env = StumpTracksEnv()
    obs, _ = env.reset(seed=0, options={"task": FLAT})
    w = env.walker
    # Box2D after its second step: hips 0.29 / 0.21, knees -0.82 / -0.83, hull at 5.71 m.
    assert obs[4] == pytest.approx(0.29, abs=0.05) and obs[9] == pytest.approx(0.21, abs=0.05)
    assert -1.0 < obs[6] - 1.0 < -0.75 and -1.0 < obs[11] - 1.0 < -0.75
    assert w.head.position.y == pytest.approx(5.71, abs=0.03)
    # The joints are closed again and the feet rest on the ground's skin.
    for j in w.spec.joints:
        a = w.bodies[j.parent].local_to_world(j.parent_anchor)
        b = w.bodies[j.child].local_to_world(j.child_anchor)
        assert a.get_distance(b) < 5e-3
    for name in ("left_lower", "right_lower"):
        body = w.bodies[name]
        low = min(body.local_to_world(v).y for sh in body.shapes for v in sh.get_vertices())
        assert 0.0 < low - TERRAIN_HEIGHT < 0.03


def test_spawn_out_of_reach_of_the_ground_only_closes_the_joints():
    # Parkour's rule: hull 2.5 m above the pad, the repaired legs end about 5 cm above it.
    spec = get_body("classic_bipedal")
    space = _space_with_ground()
    walker = build_walker(space, spec, 5.0, TERRAIN_HEIGHT, root_height=2.5)
    assert walker.head.position.y == pytest.approx(TERRAIN_HEIGHT + 2.5 + 0.085, abs=0.01)
    for j in spec.joints:
        a = walker.bodies[j.parent].local_to_world(j.parent_anchor)
        b = walker.bodies[j.child].local_to_world(j.child_anchor)
        assert a.get_distance(b) < 5e-3
    knees = [walker.bodies[j.child].angle - walker.bodies[j.parent].angle for j in spec.motors[1::2]]
    assert all(-0.1 - spec.limit_slack - 1e-3 < k < -0.1 + spec.limit_slack + 1e-3 for k in knees)
    assert all(v.length == 0.0 for v in (b.velocity for b in walker.bodies.values()))


def test_settle_is_cached_and_the_cache_changes_no_bit():
    actions = np.random.default_rng(5).uniform(-1, 1, (120, 4))

    def run():
        env = StumpTracksEnv()
        out = [env.reset(seed=7, options={"task": FLAT})[0]]
        out += [env.step(a)[0] for a in actions]
        return np.concatenate(out).tobytes()

    settle._SETTLED.clear()
    computed = run()
    assert len(settle._SETTLED) == 1
    assert run() == computed  # from the cache


def test_contact_margin_reports_a_foot_1_cm_above_the_ground():
    spec = _consistent(get_body("classic_bipedal"))
    assert spec.contact_margin == pytest.approx(0.02)
    for clearance, touching in ((0.01, True), (0.03, False)):
        space = _space_with_ground(gravity=(0.0, 0.0))
        walker = build_walker(space, spec, 5.0, TERRAIN_HEIGHT, clearance=clearance)
        space.step(0.0025)
        assert (walker.contacts[2] > 0) is touching  # left_lower
    # Without the margin, 1 cm is no contact.
    space = _space_with_ground(gravity=(0.0, 0.0))
    walker = build_walker(space, replace(spec, contact_margin=0.0), 5.0, TERRAIN_HEIGHT,
                          clearance=0.01)
    space.step(0.0025)
    assert walker.contacts[2] == 0


def test_contact_margin_keeps_bare_polygon_mass_and_inertia():
    spec = _consistent(get_body("classic_bipedal"))
    spaces = pymunk.Space(), pymunk.Space()  # kept alive: a freed space takes its shapes' mass with it
    with_margin = build_walker(spaces[0], spec, 0.0, 0.0)
    bare = build_walker(spaces[1], replace(spec, contact_margin=0.0), 0.0, 0.0)
    for name, body in with_margin.bodies.items():
        assert body.mass == bare.bodies[name].mass
        assert body.moment == bare.bodies[name].moment
    # the original's hull: 976 px^2 at density 5
    assert with_margin.bodies["hull"].mass == pytest.approx(5 * 976 / 900)


def test_lagged_contacts_report_the_state_at_the_start_of_the_step():
    spec = _consistent(get_body("classic_bipedal"))
    assert spec.contacts_lag_one_step
    space = _space_with_ground(gravity=(0.0, 0.0))
    walker = build_walker(space, spec, 5.0, TERRAIN_HEIGHT, clearance=0.01)
    walker.apply_action([0.0] * 4)
    space.step(0.0025)
    assert walker.contacts[2] > 0 and walker.joint_observation()[4] == 0.0  # not yet
    walker.apply_action([0.0] * 4)  # the next step begins
    assert walker.joint_observation()[4] == 1.0
    walker.touched = True
    assert not walker.fallen
    walker.apply_action([0.0] * 4)
    assert walker.fallen
