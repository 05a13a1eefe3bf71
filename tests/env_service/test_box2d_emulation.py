"""Box2D's step on Chipmunk (env_service/bodies/box2d.py), and classic_bipedal as the original builds it.

The figures quoted are the original's (TeachMyAgent on pybox2d 2.3.10), measured side by side with
the same tasks, seeds and actions.
"""

import math
from dataclasses import replace

import numpy as np
import pymunk
import pytest

from env_service.bodies import build_walker, get_body
from env_service.bodies.box2d import ANGULAR_SLOP, LINEAR_SLOP, island_order
from env_service.bodies.builder import initial_poses
from env_service.bodies.spec import BodySpec, JointSpec, MotorSpec, PartSpec, box
from env_service.constants import CAT_TERRAIN, COLLTYPE_TERRAIN, DT, TERRAIN_HEIGHT
from env_service.parkour.env import ParkourEnv
from env_service.stepping import step_world
from env_service.stump_tracks import StumpTracksEnv
from env_service.test_sets import load_test_set

FLAT = {"stump_height": 0.0, "obstacle_spacing": 6.0}


def _space_with_ground(y=TERRAIN_HEIGHT, gravity=(0.0, -10.0)):
    space = pymunk.Space()
    space.gravity = gravity
    space.iterations = 100
    space.collision_slop = 0.005
    ground = pymunk.Poly(space.static_body, [(-10, 0), (30, 0), (30, y), (-10, y)])
    ground.filter = pymunk.ShapeFilter(categories=CAT_TERRAIN)
    ground.collision_type = COLLTYPE_TERRAIN
    ground.friction = 2.5
    space.add(ground)
    return space


def _consistent(spec):
    """The same body spawned in its joint-consistent pose (no spawn poses)."""
    return replace(spec, parts=tuple(replace(p, spawn_pose=None) for p in spec.parts),
                   spawn_height=None)


def _arm(limits=(-0.5, 0.5)):
    """A heavy block and a light arm on one motorised, limited joint."""
    base = PartSpec("base", (box(1.0, 1.0),), density=5.0, critical=True)
    arm = PartSpec("arm", (box(0.1, 1.0),), density=1.0)
    joint = JointSpec("shoulder", "base", "arm", (0.0, 0.5), (0.0, -0.5), limits=limits,
                      motor=MotorSpec(speed=6.0, torque=80.0))
    return BodySpec("arm", (base, arm), (joint,), head="base")


def _angle(walker, joint):
    return walker.bodies[joint.child].angle - walker.bodies[joint.parent].angle - joint.reference_angle


def test_a_limit_is_overshot_within_a_step_and_pulled_back_without_rebound():
    """Box2D's limit joins a step only if the joint starts it at the limit: driven at 6 rad/s, the
    arm passes 0.5 by up to 0.12 rad in that step, is pulled back to the slop past the limit by the
    next step's position solver, and stays there while the motor pushes (Chipmunk's sub-stepped
    limits held within 0.01 rad)."""
    spec = _arm()
    space = pymunk.Space()  # no gravity
    space.iterations = 100
    walker = build_walker(space, spec, 0.0, 0.0)
    joint = spec.joints[0]
    angles, speeds = [], []
    for _ in range(8):
        walker.apply_action([1.0])
        step_world(space, walker.solver)
        angles.append(_angle(walker, joint))
        speeds.append(walker.bodies["arm"].angular_velocity - walker.bodies["base"].angular_velocity)
    crossing = next(k for k, a in enumerate(angles) if a > 0.5)
    assert angles[crossing] - 0.5 > 0.05  # past the limit within the step
    for a, w in zip(angles[crossing + 1:], speeds[crossing + 1:]):
        assert a == pytest.approx(0.5 + ANGULAR_SLOP, abs=2e-3)  # pulled back to the slop...
        assert abs(w) < 0.05  # ... with no speed left to bounce


def test_positions_are_integrated_with_the_solved_velocity():
    """Box2D's order: a free body falls g dt^2 in its first step (Chipmunk's own order: 0)."""
    spec = _arm(limits=None)
    space = pymunk.Space()
    space.gravity = (0.0, -10.0)
    walker = build_walker(space, spec, 0.0, 0.0)
    y0 = walker.head.position.y
    step_world(space, walker.solver)
    assert walker.head.position.y - y0 == pytest.approx(-10.0 * DT * DT, abs=1e-12)
    assert walker.head.velocity.y == pytest.approx(-10.0 * DT, abs=1e-12)


def test_island_order_follows_pybox2d_lists():
    # Bodies created hull, left thigh, left shin, right thigh, right shin: the island grows from the
    # right shin and takes the right knee, right hip, left hip, left knee.
    spec = get_body("classic_bipedal")
    names = [spec.joints[k].name for k in island_order(spec)]
    assert names == ["right_knee", "right_hip", "left_hip", "left_knee"]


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
    # Real ranges [-0.85, 1.05] (left) and [-0.75, 1.15] (right); the slop is the solver's.
    limits = {(c.a, c.b): (c.min, c.max) for c in space.constraints
              if isinstance(c, pymunk.RotaryLimitJoint)}
    hull = walker.bodies["hull"]
    assert limits[(hull, walker.bodies["left_upper"])] == pytest.approx((-0.85, 1.05))
    assert limits[(hull, walker.bodies["right_upper"])] == pytest.approx((-0.75, 1.15))
    # The knee has no reference angle: limits as written.
    assert limits[(walker.bodies["left_upper"], walker.bodies["left_lower"])] == pytest.approx((-1.6, -0.1))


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


def _joints_closed(walker, tolerance=LINEAR_SLOP):
    for j in walker.spec.joints:
        a = walker.bodies[j.parent].local_to_world(j.parent_anchor)
        b = walker.bodies[j.child].local_to_world(j.child_anchor)
        assert a.get_distance(b) < tolerance, j.name


def test_stump_tracks_first_steps_are_the_originals():
    """The reset step repairs the 16 px spawn and stops the shins at their time of impact (the
    original: hips 0.092 / 0.032, knees -0.14 / -0.146, hull 5.684 m); the next lands them and
    folds the knees (0.287 / 0.214, -0.82 / -0.834, 5.714 m)."""
    env = StumpTracksEnv()
    obs, _ = env.reset(seed=0, options={"task": FLAT})
    hips, knees = (obs[4], obs[9]), (obs[6] - 1.0, obs[11] - 1.0)
    assert hips == pytest.approx((0.092, 0.032), abs=0.005)
    assert knees == pytest.approx((-0.14, -0.146), abs=0.01)
    assert env.walker.head.position.y == pytest.approx(5.684, abs=0.002)
    obs, *_ = env.step(np.zeros(4))
    hips, knees = (obs[4], obs[9]), (obs[6] - 1.0, obs[11] - 1.0)
    assert hips == pytest.approx((0.287, 0.214), abs=0.01)
    assert knees == pytest.approx((-0.82, -0.834), abs=0.02)
    assert env.walker.head.position.y == pytest.approx(5.714, abs=0.006)
    _joints_closed(env.walker)


def test_a_limp_walker_folds_its_knees_in_parkour_as_the_originals():
    """Walking set task 0, seed 0, zero actions: the reset step closes the joints 0.5 m above the
    pad (the original: knees -0.181 / -0.236, hull 5.918 m); the walker lands on its legs, which
    fold (the original's knees at -1.529 at step 20, hull 5.329 m) onto their stops, where the hull
    comes to rest (the original's at 5.251 m at step 50, without a bounce; ours bounces 4 cm in this
    seed, none in 14 of seeds 0-19: Chipmunk's solver converges more slowly on the heavy hull over
    the knee stops than Box2D's block-solved revolute joint). Chipmunk's sub-steps left the knees
    straight at -0.065; Chipmunk's bias on the pivots, instead of Box2D's position solver at every
    step, folded them to -1.536 by step 20."""
    env = ParkourEnv(body="classic_bipedal")
    env.reset(seed=0, options={"task": load_test_set("parkour_walking")[0]})
    w = env.walker
    knees = [j for j in w.spec.motors if j.name.endswith("knee")]
    assert [_angle(w, j) for j in knees] == pytest.approx([-0.181, -0.236], abs=0.01)
    assert w.head.position.y == pytest.approx(5.918, abs=0.005)
    _joints_closed(w)
    hull = []
    for _ in range(50):
        env.step(np.zeros(4))
        hull.append(w.head.position.y)
        _joints_closed(w)  # every step's position solver closes the pivots' drift (6 mm by step 20 without it)
        if len(hull) == 20:
            assert [_angle(w, j) for j in knees] == pytest.approx([-1.529, -1.529], abs=0.04)
            assert hull[-1] == pytest.approx(5.329, abs=0.02)
    low = min(hull)
    assert hull[-1] == pytest.approx(5.251, abs=0.02) and max(hull[hull.index(low):]) - low < 0.06


def test_the_fishs_tail_stroke_travels_as_far_as_the_originals():
    """The three body motors in a square wave (+1 for 10 steps, -1 for 10), fin motor 0, swimming set
    task 0, 300 steps: the original's fish travels 5.79 m (ours with sub-steps: 3.69 m)."""
    env = ParkourEnv(body="fish")
    env.reset(seed=0, options={"task": load_test_set("parkour_swimming")[0]})
    x0 = env.walker.head.position.x
    assert env.walker.solver.exact  # in water: Box2D's position solver at every step
    for k in range(300):
        a = 1.0 if (k // 10) % 2 == 0 else -1.0
        env.step([a, a, a, 0.0])
    assert 5.2 < env.walker.head.position.x - x0 < 6.4


def test_the_amphibian_is_created_straight_and_its_knees_are_pushed_in():
    # As the original: knees created at 0, past their -0.1 limit; its feet, created in the ground's
    # skin, go back where they were (Box2D's impact at time 0): knees -0.015 after the reset.
    env = ParkourEnv(body="amphibious_bipedal")
    env.reset(seed=0, options={"task": load_test_set("parkour_walking")[0]})
    knees = [_angle(env.walker, j) for j in env.walker.spec.motors if j.name.endswith("knee")]
    assert all(-0.04 < k < 0.0 for k in knees)


def test_stump_tracks_feet_touch_the_ground_as_often_as_the_originals():
    """Random actions (default_rng([seed, 7])), seeds 0-19 on flat ground, first 100 steps: the
    original's feet report contact on 0.45 / 0.47 of the steps (ours with sub-steps: 0.27 / 0.25)."""
    env = StumpTracksEnv()
    flags = []
    for seed in range(20):
        rng = np.random.default_rng([seed, 7])
        env.reset(seed=seed, options={"task": FLAT})
        for _ in range(100):
            obs, _, term, trunc, _ = env.step(rng.uniform(-1.0, 1.0, 4))
            flags.append((obs[8], obs[13]))
            if term or trunc:
                break
    rates = np.mean(flags, axis=0)
    assert all(0.38 < r < 0.55 for r in rates), rates


def test_contact_flags_are_those_found_at_the_start_of_the_step():
    """Chipmunk's collision detection opens its step, as Box2D's contact update does: a foot that
    enters the ground's skin during a step is reported by the next one."""
    spec = _consistent(get_body("classic_bipedal"))
    space = _space_with_ground(gravity=(0.0, 0.0))
    walker = build_walker(space, spec, 5.0, TERRAIN_HEIGHT, clearance=0.03)
    for body in walker.bodies.values():
        body.velocity = (0.0, -1.0)  # 2 cm per step: into the 2 cm skin during the first step
    walker.apply_action([0.0] * 4)
    step_world(space, walker.solver)
    assert walker.joint_observation()[4] == 0.0
    walker.apply_action([0.0] * 4)
    step_world(space, walker.solver)
    assert walker.joint_observation()[4] == 1.0


def test_contact_margin_reports_a_foot_1_cm_above_the_ground():
    spec = _consistent(get_body("classic_bipedal"))
    assert spec.contact_margin == pytest.approx(0.02)
    for clearance, touching in ((0.01, True), (0.03, False)):
        space = _space_with_ground(gravity=(0.0, 0.0))
        walker = build_walker(space, spec, 5.0, TERRAIN_HEIGHT, clearance=clearance)
        step_world(space, walker.solver)
        assert (walker.contacts[2] > 0) is touching  # left_lower
    # Without the margin, 1 cm is no contact.
    space = _space_with_ground(gravity=(0.0, 0.0))
    walker = build_walker(space, replace(spec, contact_margin=0.0), 5.0, TERRAIN_HEIGHT,
                          clearance=0.01)
    step_world(space, walker.solver)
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


def test_continuous_collision_stops_feet_at_their_time_of_impact_and_reports_the_contact():
    """Box2D's continuous collision (on for walkers, issue 23 item 5): a foot driven into the ground
    within a step is sent back to Box2D's TOI target, its contact is reported in that step, and the
    run stays deterministic."""
    import numpy as np

    from env_service.bodies.box2d import LINEAR_SLOP, TOI_TOLERANCE, _deepest, _terrain_near
    from env_service.stump_tracks import StumpTracksEnv

    def run():
        env = StumpTracksEnv()
        env.reset(seed=3)
        assert env.walker.solver.continuous
        rng = np.random.default_rng([3, 7])
        feet = [i for i, p in enumerate(env.body_spec.parts) if p.contact_sensor]
        flags, hits = [], 0
        for _ in range(60):
            obs, _, term, _, _ = env.step(rng.uniform(-1, 1, 4))
            solver = env.walker.solver
            for k, i in enumerate(feet):
                if solver.impacts[i]:
                    hits += 1
                    assert obs[8 + 5 * k] == 1.0  # the foot's contact flag in the same step
                    depth = _deepest(solver._solid[i], _terrain_near(solver._solid[i]))
                    assert depth > LINEAR_SLOP - env.body_spec.contact_margin - 2 * TOI_TOLERANCE
            flags.append(obs.tobytes())
            if term:
                break
        return hits, flags

    hits, flags = run()
    assert hits > 0
    assert run() == (hits, flags)


def test_continuous_collision_is_for_walkers_and_the_fast_physics_has_none():
    """Walkers get it in both envs; climbers, the fish and the amphibian never (the original's TOI
    matters for feet landing, and their statistics agree without it); physics="fast" gives the step
    without it: no impact ever, and a landing foot's contact a step later."""
    import numpy as np

    from env_service.parkour.env import ParkourEnv
    from env_service.stump_tracks import StumpTracksEnv

    for env, expected in [(StumpTracksEnv(), True), (ParkourEnv(), True), (StumpTracksEnv(body="amphibious_bipedal"), False),
                          (ParkourEnv(body="fish"), False), (ParkourEnv(body="climbing_profile_chimpanzee"), False),
                          (StumpTracksEnv(physics="fast"), False), (ParkourEnv(physics="fast"), False)]:
        env.reset(seed=0)
        assert env.walker.solver.continuous is expected, env.body_spec.name
        assert env.walker.solver.joints_each_step is (env.physics == "box2d" and env.body_spec.kind != "climber"
                                                      and env.body_spec.kind != "swimmer")

    from env_service.bodies.box2d import LINEAR_SLOP, TOI_TOLERANCE, _deepest, _terrain_near

    def landings(physics):
        """Steps that end with a foot past Box2D's TOI target yet not reported in contact, and
        whether that foot's flag is up in the next step."""
        env = StumpTracksEnv(physics=physics)
        env.reset(seed=3)
        solver = env.walker.solver
        trigger = LINEAR_SLOP - env.body_spec.contact_margin + TOI_TOLERANCE
        feet = [i for i, p in enumerate(env.body_spec.parts) if p.contact_sensor]
        rng = np.random.default_rng([3, 7])
        late, impacts, pending = [], 0, []
        for _ in range(300):
            obs, _, term, _, _ = env.step(rng.uniform(-1, 1, 4))
            late.extend(obs[8 + 5 * k] == 1.0 for k in pending)
            impacts += sum(solver.impacts)
            pending = [k for k, i in enumerate(feet) if obs[8 + 5 * k] == 0.0
                       and _deepest(solver._solid[i], _terrain_near(solver._solid[i])) < trigger]
            if term:
                break
        return late, impacts

    late_on, impacts_on = landings("box2d")
    late_off, impacts_off = landings("fast")
    assert impacts_on > 0 and late_on == []
    assert impacts_off == 0 and len(late_off) >= 3 and all(late_off)
    with pytest.raises(ValueError, match="physics must be one of box2d, fast, got 'chipmunk'"):
        StumpTracksEnv(physics="chipmunk")


def test_a_time_of_impact_lies_within_the_step(monkeypatch):
    """The sweep's root finder never leaves the step: a secant step past its end (the end already
    within the TOI tolerance) gave 535 of 7,938 impacts a negative rest of the step."""
    from env_service.bodies.box2d import Box2DStep

    found, sweep = [], Box2DStep._sweep

    def recording(self, *args):
        alpha = sweep(self, *args)
        if alpha is not None:
            found.append(alpha)
        return alpha

    monkeypatch.setattr(Box2DStep, "_sweep", recording)
    env = StumpTracksEnv()
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (3000, 4))
    for k, action in enumerate(actions):
        _, _, term, trunc, _ = env.step(action)
        if term or trunc:
            env.reset(seed=k)
    assert len(found) > 500
    assert all(0.0 <= alpha <= 1.0 for alpha in found)


@pytest.mark.parametrize("body", ["climbing_profile_chimpanzee", "fish"])
def test_the_physics_option_leaves_climbers_and_the_fish_alone(body):
    """Neither continuous collision nor the per-step solver is theirs: both physics step them alike."""
    def run(physics):
        env = ParkourEnv(body=body, physics=physics)
        env.reset(seed=1)
        rng = np.random.default_rng(1)
        return [env.step(rng.uniform(-1, 1, env.action_space.shape[0]))[0].tobytes() for _ in range(60)]

    assert run("box2d") == run("fast")
