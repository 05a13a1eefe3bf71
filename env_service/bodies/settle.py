"""The spawn settle: how a body created with its joints out of place comes together, Box2D style.

The original builds some bodies (the old classic bipedal) with joint anchors 16 px apart and lets
Box2D's position solver pull them together during the first steps, without giving the bodies any
speed. pymunk corrects joints through velocities, so the same spawn would throw the walker about.
``settled_poses`` computes, once per (body, spawn, terrain nearby) and process, the pose that
Box2D's repair reaches (``settle_spawn``: projection, time of impact, the two-link fold), in a
scratch space; ``build_walker`` then places the real bodies there at rest.
"""

from __future__ import annotations

import math

import pymunk

from env_service.bodies.spec import BodySpec
from env_service.constants import DT, SUBSTEPS


def _rotate(p, angle):
    c, s = math.cos(angle), math.sin(angle)
    return (c * p[0] - s * p[1], s * p[0] + c * p[1])


SETTLE_SUBSTEPS = 40
SETTLE_ITERATIONS = 25
SETTLE_ERROR_BIAS = math.pow(0.1, 60)  # joint error left after 1 s of settling (29 % per substep)
SETTLE_REACH = 1.0  # metres around the spawn whose terrain the settle can meet
_SETTLED: dict = {}  # (spec, x, ground_y, root height, terrain nearby) -> poses
_SETTLED_MAX = 256


def settled_poses(space: pymunk.Space, spec: BodySpec, x: float, ground_y: float,
                  root_height: float, bodies: dict[str, pymunk.Body]):
    """{part: (angle, x, y)} of the walker after `settle_spawn`, from a cache.

    The settle runs in a scratch space holding a copy of the walker and of the solid terrain
    within SETTLE_REACH of where it spawns, so the real space is never stepped and a reset that
    finds the result cached gives the same bits as the one that computed it (the settle costs
    about 0.1 s; each (body, spawn, terrain nearby) is settled once per process).
    """
    bb = None
    for body in bodies.values():
        for sh in body.shapes:
            b = sh.cache_bb()
            bb = b if bb is None else bb.merge(b)
    bb = pymunk.BB(bb.left - SETTLE_REACH, bb.bottom - SETTLE_REACH, bb.right + SETTLE_REACH,
                   bb.top + SETTLE_REACH)
    walker_filter = next(iter(next(iter(bodies.values())).shapes)).filter
    terrain = []
    for sh in space.bb_query(bb, pymunk.ShapeFilter(mask=walker_filter.mask)):
        if sh.sensor or sh.body.body_type != pymunk.Body.STATIC:
            continue
        to_world = sh.body.local_to_world
        if isinstance(sh, pymunk.Poly):
            geometry = ("poly", tuple(tuple(to_world(v)) for v in sh.get_vertices()))
        elif isinstance(sh, pymunk.Segment):
            geometry = ("segment", tuple(to_world(sh.a)), tuple(to_world(sh.b)))
        elif isinstance(sh, pymunk.Circle):
            geometry = ("circle", tuple(to_world(sh.offset)))
        else:  # pragma: no cover - pymunk has no other shapes
            continue
        terrain.append((geometry, sh.radius, sh.filter.categories, sh.filter.mask))
    terrain.sort()
    key = (spec, x, ground_y, root_height, tuple(terrain))
    poses = _SETTLED.get(key)
    if poses is None:
        scratch = pymunk.Space()
        scratch.iterations = SETTLE_ITERATIONS
        scratch.solver_mode = pymunk.SolverMode.BASELINE
        for geometry, radius, categories, mask in terrain:
            if geometry[0] == "poly":
                sh = pymunk.Poly(scratch.static_body, geometry[1], radius=radius)
            elif geometry[0] == "segment":
                sh = pymunk.Segment(scratch.static_body, geometry[1], geometry[2], radius)
            else:
                sh = pymunk.Circle(scratch.static_body, radius, geometry[1])
            sh.filter = pymunk.ShapeFilter(categories=categories, mask=mask)
            scratch.add(sh)
        from env_service.bodies.builder import build_walker  # builder calls us: import here

        copy = build_walker(scratch, spec, x, ground_y, root_height=root_height, _settle=False)
        constraints = list(scratch.constraints)
        scratch.remove(*constraints)
        settle_spawn(scratch, spec, copy.bodies, constraints)
        poses = {name: (b.angle, b.position.x, b.position.y) for name, b in copy.bodies.items()}
        if len(_SETTLED) >= _SETTLED_MAX:
            _SETTLED.clear()
        _SETTLED[key] = poses
    return poses


def settle_spawn(space: pymunk.Space, spec: BodySpec, bodies: dict[str, pymunk.Body],
                 constraints, substeps: int = SETTLE_SUBSTEPS, dt: float = DT / SUBSTEPS) -> None:
    """Close the joint gaps of a misplaced spawn the way the original's first Box2D steps do.

    `bodies` are in the space, `constraints` (the walker's joints) not yet. Box2D repairs joint
    errors at the position level (the bodies move, their speeds do not change) and stops a body
    that the repair drives into static ground at its time of impact (continuous collision); the
    joint this opens again is closed in the next step with that limb resting on the ground, by
    folding the limbs rather than lifting the heavy root (measured on the old bipedal: knees from
    -0.14 to -0.82, hull up 3 cm). pymunk corrects joints through velocities, so a walker created
    16 px out of joint would be thrown about. The same phases here, the walker colliding with
    nothing in between:

    1. projection: `substeps` substeps with temporary copies of the joints (no impulse is carried
       into the first real step) in which every body starts the solve at rest and feels no
       gravity, with stiff joint correction; each solve yields only correction velocities, which
       move the bodies a share of the remaining error (hull 5.6 -> 5.688 m in Stump Tracks,
       Box2D 5.684);
    2. time of impact: a body now overlapping the terrain goes back along its straight sweep from
       where it was created to the first contact-free point (bisection on the sweep fraction);
    3. fold (`_fold`): for each body that 2 moved, whose parent hangs from a body 2 did not move
       (a lower leg under its thigh under the hull), the two links are turned until both joints
       meet again, the limb's low point on the ground, choosing the foot slide and root lift that
       move the bodies least in the mass metric. (A projection cannot do this: a straight leg's
       fold is second order, so it lifts the root instead.)

    Then every velocity is cleared. With no spawn pose, or with the ground out of reach of the
    repaired limbs (Parkour's old bipedal spawns 0.5 m up), only phase 1 does anything.
    """
    temp = []
    for c in constraints:
        if isinstance(c, pymunk.PivotJoint):
            t = pymunk.PivotJoint(c.a, c.b, c.anchor_a, c.anchor_b)
        elif isinstance(c, pymunk.RotaryLimitJoint):
            t = pymunk.RotaryLimitJoint(c.a, c.b, c.min, c.max)
        else:
            continue
        t.error_bias = SETTLE_ERROR_BIAS
        t.collide_bodies = False
        temp.append(t)
    shapes = [sh for b in bodies.values() for sh in b.shapes]
    filters = [sh.filter for sh in shapes]
    start = {name: (_world_cog(b), b.angle) for name, b in bodies.items()}
    for body in bodies.values():
        body.velocity_func = _at_rest
    space.add(*temp)
    try:
        _set_masks(shapes, filters, collide=False)
        for _ in range(substeps):
            space.step(dt)
        _set_masks(shapes, filters, collide=True)
        landed = [name for name, b in bodies.items()
                  if _back_to_impact(space, b, *start[name])]
        _fold(spec, bodies, landed)
    finally:
        space.remove(*temp)
        _set_masks(shapes, filters, collide=True)
        for body in bodies.values():
            body.velocity_func = pymunk.Body.update_velocity
            body.velocity = (0.0, 0.0)
            body.angular_velocity = 0.0


FOLD_LIFT_STEP, FOLD_LIFT_MAX = 0.0025, 0.1  # metres the fold may lift the grand-parent
FOLD_SLIDE_STEP, FOLD_SLIDE_MAX = 0.0125, 0.5  # metres a landed limb's low point may slide


def _fold(spec: BodySpec, bodies: dict[str, pymunk.Body], landed: list[str]) -> None:
    """Phase 3 of settle_spawn: close the joints that the time of impact opened again.

    Each landed limb with its parent forms a two-link chain from a grand-parent that did not land
    (the hull): the limb keeps its low point on the ground (it may slide along it) and the two
    links turn until both joints meet, an intersection of two circles; the grand-parent may rise.
    Of all the lifts and slides (grids of FOLD_*_STEP) whose joints stay within their limits, the
    one that moves the bodies least in the mass metric (sum of m |d cog|^2 + I d angle^2) wins:
    the configuration a mass-weighted position projection such as Box2D's converges to. It
    reproduces the original's old bipedal after its second step: thighs 0.235 / 0.266 rad
    (Box2D 0.237 / 0.264), knees -0.89 / -0.91 (-0.82 / -0.83), hull up 2.5 cm (3 cm).
    """
    joint_of = {j.child: j for j in spec.joints}
    chains: dict[str, list] = {}
    for name in landed:
        lower = joint_of.get(name)
        upper = joint_of.get(lower.parent) if lower is not None else None
        if upper is None or upper.parent in landed or lower.parent in landed:
            continue
        limb = bodies[name]
        low = _lowest_vertex(limb)
        chains.setdefault(upper.parent, []).append(
            (upper, lower, bodies[lower.parent], limb, low, limb.world_to_local(low)))
    for grand_name, group in chains.items():
        grand = bodies[grand_name]
        best = None
        for i in range(int(round(FOLD_LIFT_MAX / FOLD_LIFT_STEP)) + 1):
            lift = i * FOLD_LIFT_STEP
            total, choice = grand.mass * lift * lift, []
            for upper, lower, mid, limb, low, low_local in group:
                h = grand.local_to_world(upper.parent_anchor)
                hip = (h.x, h.y + lift)
                leg = None
                n = int(round(FOLD_SLIDE_MAX / FOLD_SLIDE_STEP))
                for k in range(-n, n + 1):
                    foot = (low[0] + k * FOLD_SLIDE_STEP, low[1])
                    sol = _two_link(spec, grand.angle, mid, limb, upper, lower, hip, foot,
                                    low_local)
                    if sol is None:
                        continue
                    a_mid, a_limb = sol
                    cost = (_displacement(mid, upper.child_anchor, hip, a_mid)
                            + _displacement(limb, low_local, foot, a_limb))
                    if leg is None or cost < leg[0]:
                        leg = (cost, hip, foot, a_mid, a_limb)
                if leg is None:
                    break
                total += leg[0]
                choice.append(leg)
            else:
                if best is None or total < best[0]:
                    best = (total, lift, choice)
        if best is None:
            continue  # cannot close: leave it to the physics
        _, lift, choice = best
        grand.position = (grand.position.x, grand.position.y + lift)
        for (upper, lower, mid, limb, _, low_local), (_, hip, foot, a_mid, a_limb) in zip(
                group, choice):
            _place_anchor(mid, upper.child_anchor, hip, a_mid)
            _place_anchor(limb, low_local, foot, a_limb)


def _displacement(body: pymunk.Body, local, world, angle: float) -> float:
    """Mass-metric cost of putting `body`'s point `local` at `world` with `angle`."""
    r = _rotate(local, angle)
    c = _rotate(body.center_of_gravity, angle)
    c0 = _world_cog(body)
    dx, dy = world[0] - r[0] + c[0] - c0[0], world[1] - r[1] + c[1] - c0[1]
    da = angle - body.angle
    return body.mass * (dx * dx + dy * dy) + body.moment * da * da


def _two_link(spec: BodySpec, grand_angle: float, mid, limb, upper, lower, hip, foot, foot_local):
    """Angles (mid, limb) that join hip -> mid -> limb -> foot within the limits, or None."""
    seg_mid = (lower.parent_anchor[0] - upper.child_anchor[0],
               lower.parent_anchor[1] - upper.child_anchor[1])
    seg_limb = (lower.child_anchor[0] - foot_local[0], lower.child_anchor[1] - foot_local[1])
    l1, l2 = math.hypot(*seg_mid), math.hypot(*seg_limb)
    dx, dy = foot[0] - hip[0], foot[1] - hip[1]
    d = math.hypot(dx, dy)
    if not (abs(l1 - l2) < d < l1 + l2):
        return None
    along = (l1 * l1 - l2 * l2 + d * d) / (2 * d)
    across = math.sqrt(max(0.0, l1 * l1 - along * along))
    found = None
    for side in (1.0, -1.0):
        kx = hip[0] + (along * dx - side * across * dy) / d
        ky = hip[1] + (along * dy + side * across * dx) / d
        a_mid = _wrap_near(math.atan2(ky - hip[1], kx - hip[0])
                           - math.atan2(seg_mid[1], seg_mid[0]), mid.angle)
        a_limb = _wrap_near(math.atan2(ky - foot[1], kx - foot[0])
                            - math.atan2(seg_limb[1], seg_limb[0]), limb.angle)
        if (_limit_miss(spec, upper, a_mid - grand_angle) == 0.0
                and _limit_miss(spec, lower, a_limb - a_mid) == 0.0):
            if found is None or abs(a_mid - mid.angle) < abs(found[0] - mid.angle):
                found = (a_mid, a_limb)
    return found


def _wrap_near(angle: float, ref: float) -> float:
    return ref + (angle - ref + math.pi) % (2 * math.pi) - math.pi


def _limit_miss(spec: BodySpec, joint, relative: float) -> float:
    if joint.limits is None:
        return 0.0
    a = relative - joint.reference_angle
    lo, hi = joint.limits[0] - spec.limit_slack, joint.limits[1] + spec.limit_slack
    return max(0.0, lo - a, a - hi)


def _place_anchor(body: pymunk.Body, local, world, angle: float) -> None:
    """Turn `body` to `angle` and move it so that its point `local` lies at `world`."""
    body.angle = angle
    r = _rotate(local, angle)
    body.position = (world[0] - r[0], world[1] - r[1])


def _set_masks(shapes, filters, collide: bool) -> None:
    for sh, f in zip(shapes, filters):
        sh.filter = f if collide else pymunk.ShapeFilter(group=f.group, categories=f.categories,
                                                         mask=0)


def _lowest_vertex(body: pymunk.Body) -> tuple[float, float]:
    points = [body.local_to_world(v) for sh in body.shapes if isinstance(sh, pymunk.Poly)
              for v in sh.get_vertices()]
    p = min(points, key=lambda q: q.y)
    return (p.x, p.y)


def _at_rest(body, gravity, damping, dt) -> None:
    body.velocity = (0.0, 0.0)
    body.angular_velocity = 0.0


def _world_cog(body: pymunk.Body) -> tuple[float, float]:
    p = body.local_to_world(body.center_of_gravity)
    return (p.x, p.y)


def _place(body: pymunk.Body, cog, angle: float) -> None:
    body.angle = angle
    c = _rotate(body.center_of_gravity, angle)
    body.position = (cog[0] - c[0], cog[1] - c[1])


def _back_to_impact(space: pymunk.Space, body: pymunk.Body, cog0, angle0: float,
                    iterations: int = 24) -> None:
    def overlaps() -> bool:
        return any(space.shape_query(sh) for sh in body.shapes)

    if not overlaps():
        return False
    cog1, angle1 = _world_cog(body), body.angle

    def at(alpha):
        _place(body, (cog0[0] + alpha * (cog1[0] - cog0[0]), cog0[1] + alpha * (cog1[1] - cog0[1])),
               angle0 + alpha * (angle1 - angle0))

    lo, hi = 0.0, 1.0  # free at lo (where it was created), overlapping at hi
    at(lo)
    if overlaps():
        at(hi)  # created inside the terrain: leave it to the contacts
        return False
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        at(mid)
        if overlaps():
            hi = mid
        else:
            lo = mid
    at(lo)
    return True
