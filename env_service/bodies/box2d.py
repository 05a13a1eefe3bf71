"""Box2D's step on Chipmunk for one walker: the order of a step and Box2D's position solver.

The original runs Box2D 2.3 with one step per 1/50 s. A Box2D step updates contacts for the
positions it starts from, solves velocities (gravity, motors, joints and contacts as impulses; the
joints get no position feedback there), integrates positions with the solved velocities, then
moves bodies, without touching their velocities, to repair joint errors: the position solver
(non-linear Gauss-Seidel over the joints, up to 60 iterations, done when every pivot is within
``LINEAR_SLOP`` and every limit within ``ANGULAR_SLOP``). A revolute limit takes part in a step
only if the joint starts the step at or past it: a joint driven into its stop overshoots within
that step (up to its speed times 1/50 s) and is pulled back to ``ANGULAR_SLOP`` past the limit by
the position solver of the next, without rebound. Chipmunk integrates positions before it solves
and repairs joints through velocity (a bias, energy), which sub-steps had to keep small. Measured
side by side with the original, that made a limp walker's knees fold 10 % slower and bounce its
hull 14-20 cm off their stops, the fish's tail stroke push about a third less, and Stump Tracks'
walker report foot contact half as often.

``Box2DStep`` (``Walker.solver``, made by ``build_walker``) makes one Chipmunk step of 1/50 s
behave as Box2D's:

* ``begin``: every body of the walker is moved back by its velocity times dt, so that Chipmunk's
  position integration, which opens its step, brings it back: collision detection, the limits'
  activation and the solve then see the positions the step starts from, as Box2D's do;
* Chipmunk's step (``constants.ITERATIONS`` velocity iterations): limits are pure inequality
  constraints (a negligible ``max_bias``), active while the joint is past its limit; motors are
  torque-capped per step as Box2D's;
* ``end``: positions integrated with the solved velocities (Chipmunk's ``cpBodyUpdatePosition``,
  which also applies the contacts' pseudo-velocities: Chipmunk's contact correction, like Box2D's,
  moves bodies without giving them speed), then Box2D's position solver over the walker's joints,
  in the order Box2D's island holds them (``island_order``). For walkers and the amphibian
  (``joints_each_step``, set by ``build_walker``) it runs at every step, as Box2D's (at least one
  iteration), and Chipmunk's pivots have no bias of their own: their drift within a step (the
  anchors of a knee folding at 4 rad/s part by 1-2 mm a step) is closed there, without speed. When
  Chipmunk's bias closed 11.8 % of that drift a step instead, through velocity, the pivots of a
  limp walker's knees drifted 6 mm apart in 20 steps and its knees folded 0.013 rad further than
  the original's (issue 23, item 4). For climbers it runs whenever a limit that was active in the
  step is more than ``ANGULAR_SLOP`` (+ ``LIMIT_TOLERANCE``) past its limit, and their pivots keep
  a small Chipmunk bias (``PIVOT_ERROR_BIAS``) that holds them within a millimetre or so between
  repairs: their statistics agree with the original's that way, and the solver at every step
  would cost them 16 % of their steps per second.

What is not Box2D's, for speed: out of water the solver runs at most ``REPAIR_ITERATIONS``
iterations (a step that starts with no limit past its stop needs one or two), and the limits'
corrections are over-relaxed when a limit starts past its stop (the same fixed point in fewer
iterations); contacts keep Chipmunk's correction (outside the first steps and the step after an
impact). Our contacts in that solver at every step (as Box2D's) matched the limp knees as well but
made the walker's hull bounce 8.6 cm when its knees reach their stops (walking task 0, seeds 0-19;
the original's: none; ours with the contacts left to Chipmunk: none in 14 seeds of 20, at most
4 cm), and cost over 30 % of a step. In water (``exact``, set by the water while it acts on the
body) the solver runs over every joint at every step with pivots free of Chipmunk's bias, as
Box2D's: there a pivot's bias velocity feeds drag and push, and the fish's strokes came out
measurably different (a water step costs twice a dry one, so the solver adds only a few per cent). The first step of a body is Box2D's in full: no
Chipmunk bias on pivots or contacts, the position solver over contacts and joints, 60 iterations.
It closes the joints of a spawn made with joints open (``PartSpec.spawn_pose``, as the original
creates its bodies), and Box2D's continuous collision is emulated in it (``time_of_impact``): the
repair moves limbs by up to half a metre, and Box2D stops those that it drives into the terrain
where their core polygons come within ``LINEAR_SLOP`` of it (Stump Tracks' old bipedal, whose
shins then land and fold in the next step, which is Box2D's in full too; the amphibian, created
with its feet in the ground's skin, whose shins Box2D sends back to where they were created).
Box2D's continuous collision runs at every step for walkers (``continuous``, set by
``build_walker``; ``_continuous``): a foot or hull driven into the terrain within a step stops at its
time of impact and its contact begins in that step, as Box2D's time of impact (TOI) does. Without it
a landing foot sinks a median 3 cm into the ground's skin and its contact is seen a step late: Stump
Tracks' walker reported foot contact on 0.886 of the steps' two feet against the original's 0.961,
and the original with its continuous collision switched off gives what ours gave (issue 23, item 5).
Both cost Python work at every step: with them a Stump Tracks walker steps at 0.54 of the rate of
the step without either (``TrackEnv(physics="fast")``, ``build_walker(fast=True)``).
A climber's grasp sensors are bodies of their own joined to its hands (``add_attached``: a revolute
joint in the position solver) and its grasps revolute joints to the world (``add_pin``); while a
hand holds, lets go or touches the terrain (``holding``), every step runs the position solver over
contacts, pins and joints, at most ``HOLD_ITERATIONS`` (``parkour/climbing.py`` has the figures).
Bodies are read and written through Chipmunk's structs (pymunk 7.4, checked at import; the public
API otherwise).
"""

from __future__ import annotations

import math
from functools import lru_cache

import pymunk
import pymunk.batch

from env_service.bodies.spec import BodySpec

ANGULAR_SLOP = 2.0 * math.pi / 180.0  # b2_angularSlop
LINEAR_SLOP = 0.005  # b2_linearSlop, metres
MAX_ANGULAR_CORRECTION = 8.0 * math.pi / 180.0  # b2_maxAngularCorrection, per iteration
POSITION_ITERATIONS = 60  # the original's world.Step(1 / 50, 6 * 30, 2 * 30)
# The position solver of a dry step after the first (Box2DStep.end): at most this many iterations,
# and a limit's correction over-relaxed by this factor when it starts past its stop (same fixed
# point, fewer Python iterations: 7 instead of 12 on average under random actions, which keeps the
# step within its time budget).
REPAIR_ITERATIONS = 8
REPAIR_RELAXATION = 1.8
# While a climber holds or touches the terrain with a hand (Box2DStep.holding): the position solver
# over its contacts, grasp pins and joints, at most this many iterations, every step. A hand held at
# the ceiling never converges (its contact and its grasp pull apart, in Box2D too); 2, 4 and 8 give
# the same climbing statistics (benchmark.parkour_dynamics, 100 episodes), 2 costs the least.
HOLD_ITERATIONS = 2
MAX_LINEAR_CORRECTION = 0.2  # b2_maxLinearCorrection, metres per iteration
BAUMGARTE = 0.2  # b2_baumgarte: the share of a contact's overlap removed per iteration
CONTACT_TOLERANCE = -3.0 * LINEAR_SLOP  # contacts are solved when none overlaps more
LIMIT_MAX_BIAS = 1e-9  # rad/s: Chipmunk's limit then only stops the approach (it needs a bias to act)
NO_BIAS = 1.0  # an error_bias of 1: Chipmunk leaves the joint's position error alone
PIVOT_ERROR_BIAS = math.pow(1.0 - 0.1, 60)  # Chipmunk's default: 11.8 % of the error per 1/50 s
_AF = pymunk.batch.ArbiterFields
_ARBITER_FIELDS = (_AF.BODY_A_ID | _AF.BODY_B_ID | _AF.NORMAL | _AF.CONTACT_COUNT | _AF.POINT_A_1 | _AF.POINT_B_1
                   | _AF.DISTANCE_1 | _AF.POINT_A_2 | _AF.POINT_B_2 | _AF.DISTANCE_2).value
# A limit within this of its slop counts as solved: when a correction of the limit and one of a
# pivot undo each other, Gauss-Seidel creeps towards the slop, and Box2D spends its 60 iterations on
# the last thousandth of a radian (measured on the old bipedal under random actions).
LIMIT_TOLERANCE = 1e-3
# Box2D's continuous collision (b2TimeOfImpact, b2World::SolveTOI): the TOI is found within a quarter
# of the slop, by secant and bisection steps in turn on the sweep, as Box2D's root finder does
TOI_TOLERANCE = 0.25 * LINEAR_SLOP
TOI_ITERATIONS = 8
TOI_BAUMGARTE = 0.75  # b2_toiBaugarte
TOI_POSITION_ITERATIONS = 20
TOI_VELOCITY_ITERATIONS = 8  # one body against its few contacts: converged long before Box2D's 180
# The step after an impact: Box2D's position solver over joints and contacts, at most this many
# iterations. Stump Tracks, 4 x 50 random-action episodes, foot contact left / right (the original
# 0.476 / 0.486): 60 gave 0.478 / 0.455, 8 gave 0.494 / 0.462, 4 gave 0.497 / 0.470. Without that
# repair (Chipmunk's bias closes the joints): 0.472 / 0.444, total p 0.008 against the original.
IMPACT_ITERATIONS = 8
# ... over the joints and the contacts found at that step's start, as Box2D's solver has them (ours
# otherwise does not). Over the joints only (False): contact 0.519 / 0.467 (left p 0.01).
IMPACT_CONTACTS = True
TERRAIN_REACH = 0.5  # metres: the pass looks for terrain this far round a part, again when it moved half


def _body_fields():
    """Indices, in doubles, of a cpBody's p (centre of gravity), v, a and w, or None when this
    pymunk's layout is not the one checked here."""
    try:
        from pymunk._chipmunk import ffi, lib

        if not pymunk.version.startswith("7.4."):
            return None
        body = pymunk.Body(2.0, 3.0)
        body.position = (11.25, 12.5)
        body.velocity = (13.75, 14.5)
        body.angle = 0.375
        body.angular_velocity = 16.25
        raw = ffi.cast("double *", body._body)
        p, v, a, w = 8, 10, 14, 15  # after the two function pointers, m, m_inv, i, i_inv, cog
        if (raw[p], raw[p + 1], raw[v], raw[v + 1], raw[a], raw[w]) == (11.25, 12.5, 13.75, 14.5, 0.375, 16.25) \
                and raw[3] == 0.5 and hasattr(lib, "pmSpaceArbiterIteratorFuncBatched"):
            return ffi, lib, p, v, a, w
    except Exception:  # pragma: no cover - another pymunk build
        pass
    return None


_FIELDS = _body_fields()
REVOLUTE, PIN = 0, 1  # the kinds of joint the position solver knows (a pin joins a body to the world)


def island_order(spec: BodySpec) -> list[int]:
    """Indices of ``spec.joints`` in the order Box2D's island solves them.

    pybox2d prepends each new body to the world's body list and each new joint to its bodies' joint
    lists; an island grows depth first from the first body of that list (the last created), taking
    each body's joints in its list's order. Parts are created in ``spec.parts`` order, joints in
    ``spec.joints`` order.
    """
    index = {p.name: i for i, p in enumerate(spec.parts)}
    return list(joint_order(len(spec.parts), tuple((index[j.parent], index[j.child]) for j in spec.joints)))


@lru_cache(maxsize=256)  # a climber's grasps come and go: a few joint layouts, met again and again
def joint_order(n_bodies: int, pairs: tuple[tuple[int, int | None], ...]) -> tuple[int, ...]:
    """``island_order`` for bodies 0..n_bodies-1 (in creation order) and joints given as (body,
    body) pairs in creation order; None for the world (a static body joins no island)."""
    joints_of: list[list[int]] = [[] for _ in range(n_bodies)]
    for k, (a, b) in enumerate(pairs):
        joints_of[a].insert(0, k)
        if b is not None:
            joints_of[b].insert(0, k)
    seen_bodies: set[int] = set()
    seen_joints: set[int] = set()
    order: list[int] = []
    for seed in reversed(range(n_bodies)):
        if seed in seen_bodies:
            continue
        seen_bodies.add(seed)
        stack = [seed]
        while stack:
            body = stack.pop()
            for k in joints_of[body]:
                if k in seen_joints:
                    continue
                seen_joints.add(k)
                order.append(k)
                a, b = pairs[k]
                other = b if a == body else a
                if other is not None and other not in seen_bodies:
                    seen_bodies.add(other)
                    stack.append(other)
    return tuple(order)


class Box2DStep:
    """The Box2D step of one walker's bodies and joints (see the module's docstring)."""

    def __init__(self, spec: BodySpec, bodies: dict[str, pymunk.Body], pivots: list[pymunk.PivotJoint]):
        self.bodies = [bodies[p.name] for p in spec.parts]
        self.pivots = list(pivots)  # Chipmunk's joints that the position solver repairs
        index = {p.name: i for i, p in enumerate(spec.parts)}
        # Joints in creation order: [kind, body a, body b (-1: the world), anchor in a's frame (from its
        # origin), anchor in b's frame (the world point for a pin), lower limit, upper limit];
        # ``_order`` turns them into ``joints``.
        self._created: list[list] = []
        for j in spec.joints:
            lo = hi = None
            if j.limits is not None:
                lo, hi = j.reference_angle + j.limits[0], j.reference_angle + j.limits[1]
            self._created.append([REVOLUTE, index[j.parent], index[j.child], tuple(j.parent_anchor),
                                  tuple(j.child_anchor), lo, hi])
        # Steps still to be Box2D's in full (see the module's docstring): the first one, and for a
        # spawn with joints open (``open_spawn``) the next one too.
        self.full_steps = 1
        self.impact_on_spawn = False
        # Box2D's continuous collision at every step (``_continuous``, ``impacts``): on for walkers
        # (builder.build_walker)
        self.continuous = False
        self.impacts = [False] * len(self.bodies)
        self.toi_parts: list[int] | None = None  # the parts the pass looks at (None: all)
        self._any_impact = False
        self._after_impact = False  # the step after an impact repairs the joints it left apart
        self._near: dict[int, tuple] = {}  # part -> (x, y, the terrain near it there)
        self._margin = spec.contact_margin
        self.last_iterations = 0  # position iterations of the last step (0: no repair was needed)
        self._space_bias = None
        self._exact = False
        self._holding = False
        self._joints_each_step = False
        self._pivot_bias = None  # the error bias Chipmunk's pivots have now (None: not set yet)
        for pivot in self.pivots:
            pivot.error_bias = NO_BIAS
        self._bind()

    def _bind(self) -> None:
        """(Re)read what the step needs of the bodies: handles, masses, the joints in island order."""
        self._start = [(0.0, 0.0, 0.0)] * len(self.bodies)  # (x, y, angle) of each cog at the step's start
        self._solid = [[sh for sh in b.shapes if not sh.sensor] for b in self.bodies]
        self.impacts = [False] * len(self.bodies)
        if _FIELDS is not None:
            ffi, lib, *_ = _FIELDS
            self._raw = [ffi.cast("double *", b._body) for b in self.bodies]
            self._handles = [b._body for b in self.bodies]
            self._update_position = lib.cpBodyUpdatePosition
            self._set_angle = lib.cpBodySetAngle
            # the space's arbiters through pymunk's batch API, one C call (see ``contacts``)
            self._index_of_id = {b.id: i for i, b in enumerate(self.bodies)}
            self._each_arbiter = lib.cpSpaceEachCachedArbiter
            self._arbiter_func = ffi.addressof(lib, "pmSpaceArbiterIteratorFuncBatched")
            self._floats = ffi.gc(lib.pmFloatArrayNew(0), lib.pmFloatArrayFree)
            self._ints = ffi.gc(lib.pmIntArrayNew(0), lib.pmIntArrayFree)
            self._arbiter_data = ffi.new("pmBatchedData *")
            self._arbiter_data.fields = _ARBITER_FIELDS
            self._arbiter_data.floatArray = self._floats
            self._arbiter_data.intArray = self._ints
        self.update_masses()

    def update_masses(self) -> None:
        """Read the bodies' masses, inertias and centres of gravity again (call it after adding a
        shape to a body, or the position solver's anchors are off) and order the joints."""
        self.inv_mass = [1.0 / b.mass for b in self.bodies]
        self.inv_inertia = [1.0 / b.moment for b in self.bodies]
        self._cogs = [b.center_of_gravity for b in self.bodies]
        self._order()

    def _order(self) -> None:
        # joints: (a, b, anchor a - cog a, anchor b - cog b (pins: the world point), lo, hi, kind)
        cogs, created = self._cogs, self._created
        self.joints = []
        for k in joint_order(len(self.bodies), tuple((j[1], None if j[2] < 0 else j[2]) for j in created)):
            kind, a, b, (pax, pay), (pbx, pby), lo, hi = created[k]
            ca = cogs[a]
            if kind != PIN:
                cb = cogs[b]
                pbx, pby = pbx - cb.x, pby - cb.y
            self.joints.append((a, b, pax - ca.x, pay - ca.y, pbx, pby, lo, hi, kind))
        self._limited = [k for k, jt in enumerate(self.joints) if jt[8] == REVOLUTE and jt[6] is not None]
        self._states = [0] * len(self.joints)  # -1 / +1: at the lower / upper limit when the step began

    def add_attached(self, parent: pymunk.Body, body: pymunk.Body, world_point, constraints=()) -> None:
        """Take ``body`` into the step, joined to ``parent`` (one of the step's bodies) at
        ``world_point`` by a revolute joint without limits. ``constraints`` are Chipmunk's that hold
        it during the velocity solve (the caller's pivot): they keep Chipmunk's default bias
        (``PIVOT_ERROR_BIAS``), with which a climber's hands and sensors move as the original's (a
        grasp's joint keeps it too, ``climbing.Grasping``)."""
        for c in constraints:
            c.error_bias = PIVOT_ERROR_BIAS
        a = self.bodies.index(parent)
        self.bodies.append(body)
        p = pymunk.Vec2d(*world_point)
        self._created.append([REVOLUTE, a, len(self.bodies) - 1, tuple(parent.world_to_local(p)),
                              tuple(body.world_to_local(p)), None, None])
        self._bind()

    def add_pin(self, body: pymunk.Body, world_point) -> list:
        """A revolute joint of ``body`` to the world at ``world_point`` (a grasp), created now: in the
        position solver from the next step. Returns its handle for ``remove_pin``."""
        p = pymunk.Vec2d(*world_point)
        pin = [PIN, self.bodies.index(body), -1, tuple(body.world_to_local(p)), (p.x, p.y), None, None]
        self._created.append(pin)
        self._order()
        return pin

    def remove_pin(self, pin: list) -> None:
        self._created.remove(pin)
        self._order()

    @property
    def holding(self) -> bool:
        """The body holds or touches the terrain with a part whose contact Box2D's position solver
        keeps in place (set before each step, by ``climbing.Grasping`` for a climber's hands): the
        step then solves the contacts, pins and joints in the position solver (at most
        ``HOLD_ITERATIONS``), without Chipmunk's corrections of the body's own pivots and contacts."""
        return self._holding

    @holding.setter
    def holding(self, value: bool) -> None:
        value = bool(value)
        if value != self._holding:
            self._holding = value
            self._apply_biases()

    def _apply_biases(self) -> None:
        """Chipmunk's corrections on or off: off (Box2D's position solver repairs) in the first steps,
        in water for the pivots (``exact``) and while ``holding``; on otherwise."""
        full = self.full_steps > 0 or self._holding or self._after_impact
        bias = NO_BIAS if full or self._exact or self._joints_each_step else PIVOT_ERROR_BIAS
        if bias != self._pivot_bias:
            self._pivot_bias = bias
            for pivot in self.pivots:
                pivot.error_bias = bias
        space = self.bodies[0].space
        if self._space_bias is None:
            self._space_bias = space.collision_bias
        collision = NO_BIAS if full else self._space_bias
        if collision != space.collision_bias:
            space.collision_bias = collision

    @property
    def open_spawn(self) -> bool:
        """The body was created with joints open (``PartSpec.spawn_pose``): its first step repairs them
        and stops limbs that this drives into the terrain at their time of impact; its second step,
        where those land, is Box2D's in full too."""
        return self.impact_on_spawn

    @open_spawn.setter
    def open_spawn(self, value: bool) -> None:
        self.impact_on_spawn = bool(value)
        self.full_steps = 2 if value else 1

    @property
    def joints_each_step(self) -> bool:
        """Box2D's position solver over the joints at every step, Chipmunk's pivots without bias (walkers
        and the amphibian; see the module's docstring)."""
        return self._joints_each_step

    @joints_each_step.setter
    def joints_each_step(self, value: bool) -> None:
        value = bool(value)
        if value != self._joints_each_step:
            self._joints_each_step = value
            self._apply_biases()

    @property
    def exact(self) -> bool:
        """Box2D's position solver over the joints at every step, pivots without Chipmunk's bias, as
        in Box2D (slower: the water sets it while it acts on the body, see the module's docstring)."""
        return self._exact

    @exact.setter
    def exact(self, value: bool) -> None:
        value = bool(value)
        if value != self._exact:
            self._exact = value
            self._apply_biases()

    # ----- the step ---------------------------------------------------------------------------
    def begin(self, dt: float) -> None:
        """Before Chipmunk's step: note which limits are active, undo the coming integration."""
        if self._any_impact:
            self._any_impact = False
            self.impacts = [False] * len(self.bodies)
        if _FIELDS is None:  # pragma: no cover - other pymunk versions
            start = []
            for body in self.bodies:
                c = body.local_to_world(body.center_of_gravity)
                start.append((c.x, c.y, body.angle))
                body.position -= body.velocity * dt
                body.angle -= body.angular_velocity * dt
            self._start = start
        else:
            _, _, p, v, a, w = _FIELDS
            start = self._start
            for i, raw in enumerate(self._raw):
                x, y, q = raw[p], raw[p + 1], raw[a]
                start[i] = (x, y, q)
                raw[p] = x - raw[v] * dt
                raw[p + 1] = y - raw[v + 1] * dt
                raw[a] = q - raw[w] * dt
        if self.full_steps and self._pivot_bias is None:
            self._apply_biases()  # the contacts are in the position solver in the first steps
        start, states, joints = self._start, self._states, self.joints
        for k in self._limited:
            ia, ib, _, _, _, _, lo, hi, _ = joints[k]
            angle = start[ib][2] - start[ia][2]
            states[k] = -1 if angle <= lo else (1 if angle >= hi else 0)

    def end(self, dt: float) -> None:
        """After Chipmunk's step: integrate positions with the new velocities, repair, and (if
        ``continuous``) stop the parts that this drove into the terrain at their time of impact."""
        spawn = self.impact_on_spawn and self.full_steps > 0
        self._end(dt)
        if self.continuous and not spawn:
            self._continuous(dt)

    def _end(self, dt: float) -> None:
        if _FIELDS is None:  # pragma: no cover - other pymunk versions
            for body in self.bodies:
                body.position += body.velocity * dt
                body.angle += body.angular_velocity * dt
            angles = [body.angle for body in self.bodies]
        else:
            update = self._update_position
            for handle in self._handles:
                update(handle, dt)
            a = _FIELDS[4]
            angles = [raw[a] for raw in self._raw]
        if self._after_impact:
            self._after_impact = False
            self.solve_positions(IMPACT_ITERATIONS, with_contacts=IMPACT_CONTACTS)
            self._apply_biases()
            return
        if self.full_steps:
            self.full_steps -= 1
            self.solve_positions(with_contacts=True)
            if self.impact_on_spawn:
                self.impact_on_spawn = False
                for body, (x, y, angle) in zip(self.bodies, self._start):
                    time_of_impact(body, (x, y), angle, LINEAR_SLOP - self._margin)
            if not self.full_steps:
                self._apply_biases()
            return
        if self._holding:
            self.solve_positions(POSITION_ITERATIONS if self._exact else HOLD_ITERATIONS, with_contacts=True)
            return
        states, joints, limit = self._states, self.joints, ANGULAR_SLOP + LIMIT_TOLERANCE
        for k in self._limited:
            state = states[k]
            if state:
                ia, ib, _, _, _, _, lo, hi, _ = joints[k]
                angle = angles[ib] - angles[ia]
                if (lo - angle if state < 0 else angle - hi) > limit:
                    self.solve_positions(POSITION_ITERATIONS if self._exact else REPAIR_ITERATIONS,
                                         relaxation=REPAIR_RELAXATION)
                    return
        if self._exact:
            self.solve_positions(POSITION_ITERATIONS)
        elif self._joints_each_step:
            # Box2D's position solver runs at every step, at least one iteration: it closes the
            # pivots' drift (1-2 mm a step at the knees of a folding leg) without giving speed
            self.solve_positions(REPAIR_ITERATIONS)
        else:
            self.last_iterations = 0

    # ----- Box2D's continuous collision --------------------------------------------------------
    def _continuous(self, dt: float) -> None:
        """Box2D's time of impact against the static terrain, for each part in ``toi_parts``: a part
        whose core comes within ``LINEAR_SLOP`` (+ a quarter of it) of the terrain at the end of the
        step goes back along its sweep to where it first came that close (``_sweep``); its contacts
        there begin (``impacts``), its velocity is solved against them alone (no restitution,
        friction), their overlap is pushed out as Box2D's TOI position solver does, and it moves on
        for the rest of the step (``_impact``). Its joints, left apart, are repaired by the next
        step's position solver (``IMPACT_ITERATIONS``, ``IMPACT_CONTACTS``)."""
        target = LINEAR_SLOP - self._margin  # a rounded shape's signed distance at Box2D's TOI target
        trigger = target + TOI_TOLERANCE
        solid, near, reach = self._solid, self._near, 0.5 * TERRAIN_REACH
        for i in range(len(solid)) if self.toi_parts is None else self.toi_parts:
            shapes = solid[i]
            if not shapes:
                continue
            x, y, angle = self._pose(i)
            # the terrain near the part, found again once it has moved TERRAIN_REACH / 2 away
            cached = near.get(i)
            if cached is None or abs(x - cached[0]) > reach or abs(y - cached[1]) > reach:
                cached = near[i] = (x, y, _terrain_near(shapes, TERRAIN_REACH))
            terrain = cached[2]
            if not terrain:
                continue
            deepest = _deepest(shapes, terrain)
            if deepest >= trigger:
                continue
            alpha = self._sweep(i, (x, y, angle), deepest, target, shapes, terrain)
            if alpha is None:
                continue
            self._impact(i, shapes, terrain, (1.0 - alpha) * dt)
            self.impacts[i] = True
            self._any_impact = True
        if self._any_impact:
            self._after_impact = True
            self._apply_biases()

    def _sweep(self, i: int, end: tuple[float, float, float], d_end: float, target: float, shapes,
               terrain) -> float | None:
        """b2TimeOfImpact for part ``i`` swept straight from its pose at the step's start to ``end``
        (cog x, y, angle), where its smallest signed distance to the ``terrain`` is ``d_end``: the
        fraction of the sweep at which it first comes within ``target`` (+- ``TOI_TOLERANCE``) of the
        terrain, with the part placed there; None (the part left at ``end``) where Box2D finds no
        impact, the cores already overlapping at the start. An impact already at the start gives 0.
        The root is found as Box2D's finder does, secant and bisection steps in turn."""
        x0, y0, a0 = self._start[i]
        x1, y1, a1 = end
        place = self._set_pose
        place(i, x0, y0, a0)
        d0 = _deepest(shapes, terrain)
        if d0 <= -self._margin:  # cores overlap: Box2D gives up on continuous collision
            place(i, x1, y1, a1)
            return None
        if d0 < target + TOI_TOLERANCE:
            return 0.0
        lo, d_lo, hi, d_hi = 0.0, d0, 1.0, d_end
        for k in range(TOI_ITERATIONS):
            t = 0.5 * (lo + hi)
            if k % 2 == 0 and d_lo != math.inf:  # no contact at lo: nothing to interpolate
                secant = lo + (target - d_lo) * (hi - lo) / (d_hi - d_lo)
                if lo < secant < hi:  # outside when the end itself is within the tolerance
                    t = secant
            place(i, x0 + t * (x1 - x0), y0 + t * (y1 - y0), a0 + t * (a1 - a0))
            d = _deepest(shapes, terrain)
            if d < target - TOI_TOLERANCE:
                hi, d_hi = t, d
            elif d > target + TOI_TOLERANCE:
                lo, d_lo = t, d
            else:
                return t
        place(i, x0 + lo * (x1 - x0), y0 + lo * (y1 - y0), a0 + lo * (a1 - a0))
        return lo

    def _impact(self, i: int, shapes, terrain, h: float) -> None:
        """Box2D's TOI sub-step of part ``i`` at its time of impact (b2Island::SolveTOI)."""
        cx, cy, angle = self._pose(i)
        # (r x, r y, normal x, normal y (terrain to part), separation, friction)
        points = [(ax - cx, ay - cy, nx, ny, d, mu) for ax, ay, nx, ny, d, mu in _contact_points(shapes, terrain)]
        im, ii = self.inv_mass[i], self.inv_inertia[i]
        # the TOI position solve: Box2D's toiBaumgarte (0.75), until no point is deeper than 1.5 slop
        dx = dy = da = 0.0
        for _ in range(TOI_POSITION_ITERATIONS):
            worst = 0.0
            for rx, ry, nx, ny, sep0, _ in points:
                sep = sep0 + (dx - da * ry) * nx + (dy + da * rx) * ny
                if sep < worst:
                    worst = sep
                c = TOI_BAUMGARTE * (sep + LINEAR_SLOP)
                if c < 0.0:
                    if c < -MAX_LINEAR_CORRECTION:
                        c = -MAX_LINEAR_CORRECTION
                    rn = rx * ny - ry * nx
                    impulse = -c / (im + ii * rn * rn)
                    dx += im * impulse * nx
                    dy += im * impulse * ny
                    da += ii * rn * impulse
            if worst >= -1.5 * LINEAR_SLOP:
                break
        # the velocity solve against these contacts alone (no warm start, restitution 0), friction
        # first, as Box2D's solver does
        vx, vy, w = self._velocity(i)
        normal = [0.0] * len(points)
        tangent = [0.0] * len(points)
        for _ in range(TOI_VELOCITY_ITERATIONS):
            for k, (rx, ry, nx, ny, _, mu) in enumerate(points):
                tx, ty = ny, -nx
                rt = rx * ty - ry * tx
                vt = (vx - w * ry) * tx + (vy + w * rx) * ty
                limit = mu * normal[k]
                new = tangent[k] - vt / (im + ii * rt * rt)
                new = -limit if new < -limit else (limit if new > limit else new)
                lam, tangent[k] = new - tangent[k], new
                vx += im * lam * tx
                vy += im * lam * ty
                w += ii * rt * lam
                rn = rx * ny - ry * nx
                vn = (vx - w * ry) * nx + (vy + w * rx) * ny
                new = normal[k] - vn / (im + ii * rn * rn)
                if new < 0.0:
                    new = 0.0
                lam, normal[k] = new - normal[k], new
                vx += im * lam * nx
                vy += im * lam * ny
                w += ii * rn * lam
        self._set_pose(i, cx + dx + vx * h, cy + dy + vy * h, angle + da + w * h)
        self._set_velocity(i, vx, vy, w)

    # ----- a part's pose and velocity, as Box2D's sweep holds them (the centre of gravity) --------
    def _pose(self, i: int) -> tuple[float, float, float]:
        if _FIELDS is None:  # pragma: no cover - other pymunk versions
            body = self.bodies[i]
            c = body.local_to_world(body.center_of_gravity)
            return c.x, c.y, body.angle
        _, _, p, _, a, _ = _FIELDS
        raw = self._raw[i]
        return raw[p], raw[p + 1], raw[a]

    def _set_pose(self, i: int, x: float, y: float, angle: float) -> None:
        if _FIELDS is None:  # pragma: no cover
            body = self.bodies[i]
            body.angle = angle
            c = body.center_of_gravity.rotated(angle)
            body.position = (x - c.x, y - c.y)
            return
        p = _FIELDS[2]
        raw = self._raw[i]
        raw[p] = x
        raw[p + 1] = y
        self._set_angle(self._handles[i], angle)  # sets a and the transform from p

    def _velocity(self, i: int) -> tuple[float, float, float]:
        if _FIELDS is None:  # pragma: no cover
            body = self.bodies[i]
            return body.velocity.x, body.velocity.y, body.angular_velocity
        _, _, _, v, _, w = _FIELDS
        raw = self._raw[i]
        return raw[v], raw[v + 1], raw[w]

    def _set_velocity(self, i: int, vx: float, vy: float, w: float) -> None:
        if _FIELDS is None:  # pragma: no cover
            body = self.bodies[i]
            body.velocity, body.angular_velocity = (vx, vy), w
            return
        _, _, _, v, _, wi = _FIELDS
        raw = self._raw[i]
        raw[v] = vx
        raw[v + 1] = vy
        raw[wi] = w

    # ----- Box2D's position solver ------------------------------------------------------------
    def contacts(self) -> list[tuple]:
        """The walker's contact points with the terrain found at the step's start, from Chipmunk's
        arbiters: (part index, the point relative to the part's cog in the part's frame at the step's
        start, the terrain's point, the unit normal from the terrain towards the part), sorted."""
        if _FIELDS is None:  # pragma: no cover - other pymunk versions: the public API
            return self._contacts_public()
        floats, ints = self._floats, self._ints
        floats.num = ints.num = 0
        self._each_arbiter(self.bodies[0].space._space, self._arbiter_func, self._arbiter_data)
        n = ints.num // 3
        f, i, index, start = floats.arr, ints.arr, self._index_of_id, self._start
        out = []
        for k in range(n):
            count = i[3 * k + 2]
            if not count:
                continue  # cached from an earlier step, not touching now
            ka, kb = index.get(i[3 * k]), index.get(i[3 * k + 1])
            if (ka is None) == (kb is None):
                continue  # none or both of the walker's parts (never in our spaces)
            o = 12 * k
            nx, ny = f[o], f[o + 1]  # from body a towards body b
            for m in range(count):
                q = o + 2 + 5 * m  # point a (2), point b (2), distance
                if ka is None:  # the walker's part is body b
                    part, wx, wy, tx, ty, ux, uy = kb, f[q + 2], f[q + 3], f[q], f[q + 1], nx, ny
                else:
                    part, wx, wy, tx, ty, ux, uy = ka, f[q], f[q + 1], f[q + 2], f[q + 3], -nx, -ny
                x0, y0, a0 = start[part]
                c, s = math.cos(a0), math.sin(a0)
                dx, dy = wx - x0, wy - y0
                out.append((part, c * dx + s * dy, c * dy - s * dx, tx, ty, ux, uy))
        out.sort()  # Chipmunk's cache is a hash set over memory addresses: fix the order
        return out

    def _contacts_public(self) -> list[tuple]:  # pragma: no cover - other pymunk versions
        out = []
        for part, body in enumerate(self.bodies):
            x0, y0, a0 = self._start[part]
            c, s = math.cos(a0), math.sin(a0)

            def add(arbiter, part=part, x0=x0, y0=y0, c=c, s=s):
                if arbiter.shapes[1].body.body_type != pymunk.Body.STATIC:
                    return
                points = arbiter.contact_point_set
                nx, ny = points.normal  # from this part towards the terrain
                for point in points.points:
                    dx, dy = point.point_a.x - x0, point.point_a.y - y0
                    out.append((part, c * dx + s * dy, c * dy - s * dx, point.point_b.x, point.point_b.y,
                                -nx, -ny))

            body.each_arbiter(add)
        out.sort()
        return out

    def solve_positions(self, iterations: int = POSITION_ITERATIONS, with_contacts: bool = False,
                        relaxation: float = 1.0) -> int:
        """Box2D's position solver over the joints, and the contacts with the terrain first in each
        iteration if ``with_contacts`` (velocities untouched), each limit's correction scaled by
        ``relaxation``; returns the iterations done."""
        n = len(self.bodies)
        if _FIELDS is None:  # pragma: no cover
            cog = [b.local_to_world(b.center_of_gravity) for b in self.bodies]
            cx, cy, ang = [c.x for c in cog], [c.y for c in cog], [b.angle for b in self.bodies]
        else:
            _, _, p, _, a, _ = _FIELDS
            raw = self._raw
            cx = [r[p] for r in raw]
            cy = [r[p + 1] for r in raw]
            ang = [r[a] for r in raw]
        x0, y0, a0 = cx[:], cy[:], ang[:]
        im, ii, states = self.inv_mass, self.inv_inertia, self._states
        cos, sin = math.cos, math.sin
        slop, max_corr = ANGULAR_SLOP, MAX_ANGULAR_CORRECTION
        slop_ok, lin_ok = slop + LIMIT_TOLERANCE, LINEAR_SLOP * LINEAR_SLOP
        contacts = self.contacts() if with_contacts else ()
        done = 0
        for _ in range(iterations):
            done += 1
            ok = True
            for part, qx, qy, tx, ty, nx, ny in contacts:
                # Box2D's contact: a point fixed on the part against the terrain's plane, pushed out
                # by BAUMGARTE of its overlap beyond LINEAR_SLOP, at most MAX_LINEAR_CORRECTION
                q = ang[part]
                c, s = cos(q), sin(q)
                rx, ry = c * qx - s * qy, s * qx + c * qy
                separation = (cx[part] + rx - tx) * nx + (cy[part] + ry - ty) * ny
                if separation < CONTACT_TOLERANCE:
                    ok = False
                err = BAUMGARTE * (separation + LINEAR_SLOP)
                if err < 0.0:
                    if err < -MAX_LINEAR_CORRECTION:
                        err = -MAX_LINEAR_CORRECTION
                    mp, jp = im[part], ii[part]
                    rn = rx * ny - ry * nx
                    impulse = -err / (mp + jp * rn * rn)
                    cx[part] += mp * impulse * nx
                    cy[part] += mp * impulse * ny
                    ang[part] += jp * rn * impulse
            for k, (ia, ib, lax, lay, lbx, lby, lo, hi, kind) in enumerate(self.joints):
                if kind:  # PIN
                    if not self._solve_pin(cx, cy, ang, ia, lax, lay, lbx, lby):
                        ok = False
                    continue
                ja, jb = ii[ia], ii[ib]
                state = states[k]
                if state:
                    # the limit: full correction past the slop, at most max_corr, split by inertia
                    if state < 0:
                        c = ang[ib] - ang[ia] - lo
                        if c < -slop_ok:
                            ok = False
                        c += slop
                        if c > 0.0:
                            c = 0.0
                        elif c < -max_corr:
                            c = -max_corr
                    else:
                        c = ang[ib] - ang[ia] - hi
                        if c > slop_ok:
                            ok = False
                        c -= slop
                        if c < 0.0:
                            c = 0.0
                        elif c > max_corr:
                            c = max_corr
                    if c:
                        c *= relaxation / (ja + jb)
                        ang[ia] += ja * c
                        ang[ib] -= jb * c
                # the pivot: the 2x2 effective-mass solve of Box2D's revolute joint
                qa, qb = ang[ia], ang[ib]
                ca, sa, cb, sb = cos(qa), sin(qa), cos(qb), sin(qb)
                rax, ray = ca * lax - sa * lay, sa * lax + ca * lay
                rbx, rby = cb * lbx - sb * lby, sb * lbx + cb * lby
                ex = cx[ib] + rbx - cx[ia] - rax
                ey = cy[ib] + rby - cy[ia] - ray
                if ex * ex + ey * ey > lin_ok:
                    ok = False
                ma, mb = im[ia], im[ib]
                m = ma + mb
                k11 = m + ja * ray * ray + jb * rby * rby
                k12 = -ja * rax * ray - jb * rbx * rby
                k22 = m + ja * rax * rax + jb * rbx * rbx
                det = k11 * k22 - k12 * k12
                if det != 0.0:
                    det = 1.0 / det
                px = det * (k12 * ey - k22 * ex)
                py = det * (k12 * ex - k11 * ey)
                cx[ia] -= ma * px
                cy[ia] -= ma * py
                ang[ia] -= ja * (rax * py - ray * px)
                cx[ib] += mb * px
                cy[ib] += mb * py
                ang[ib] += jb * (rbx * py - rby * px)
            if ok:
                break
        self.last_iterations = done
        for i in range(n):
            if cx[i] != x0[i] or cy[i] != y0[i] or ang[i] != a0[i]:
                self._set_pose(i, cx[i], cy[i], ang[i])
        return done

    def _solve_pin(self, cx, cy, ang, ia, lax, lay, wx, wy) -> bool:
        """Box2D's revolute joint (no limit) of body ``ia`` to the world point (wx, wy)."""
        ma, ja = self.inv_mass[ia], self.inv_inertia[ia]
        q = ang[ia]
        c, s = math.cos(q), math.sin(q)
        rx, ry = c * lax - s * lay, s * lax + c * lay
        ex, ey = wx - cx[ia] - rx, wy - cy[ia] - ry  # the world point minus the body's
        k11 = ma + ja * ry * ry
        k12 = -ja * rx * ry
        k22 = ma + ja * rx * rx
        det = k11 * k22 - k12 * k12
        if det != 0.0:
            det = 1.0 / det
        # the impulse on the world is -K^-1 C with C = world - body; the body gets its opposite
        px = det * (k22 * ex - k12 * ey)
        py = det * (k11 * ey - k12 * ex)
        cx[ia] += ma * px
        cy[ia] += ma * py
        ang[ia] += ja * (rx * py - ry * px)
        return ex * ex + ey * ey <= LINEAR_SLOP * LINEAR_SLOP


def _terrain_near(shapes, reach: float = 0.0) -> list:
    """The static, solid shapes whose bounding boxes come within ``reach`` of those of ``shapes``
    (updated to their bodies' poses), that the shapes collide with."""
    near = []
    for shape in shapes:
        bb = shape.cache_bb()
        bb = pymunk.BB(bb.left - reach, bb.bottom - reach, bb.right + reach, bb.top + reach)
        for other in shape.space.bb_query(bb, shape.filter):
            if other.body.body_type == pymunk.Body.STATIC and not other.sensor and other not in near:
                near.append(other)
    return near


if _FIELDS is not None:
    _cache_bb, _collide = _FIELDS[1].cpShapeCacheBB, _FIELDS[1].cpShapesCollide

    def _deepest(shapes, terrain) -> float:
        """The smallest signed distance (negative: overlap) of ``shapes`` (at their bodies' poses) to
        the ``terrain`` shapes, inf if none touches (Chipmunk's own collision, one C call a pair;
        polygons only: Chipmunk 7.4 flips the sign of a polygon against a segment)."""
        deepest = math.inf
        for shape in shapes:
            handle = shape._shape
            _cache_bb(handle)
            for other in terrain:
                found = _collide(handle, other._shape)
                for k in range(found.count):
                    d = found.points[k].distance
                    if d < deepest:
                        deepest = d
        return deepest

    def _contact_points(shapes, terrain) -> list[tuple]:
        """(point on the part x, y, normal from the terrain to the part x, y, distance, friction)."""
        out = []
        for shape in shapes:
            handle = shape._shape
            _cache_bb(handle)
            for other in terrain:
                found = _collide(handle, other._shape)
                mu = shape.friction * other.friction
                for k in range(found.count):
                    pt = found.points[k]
                    out.append((pt.pointA.x, pt.pointA.y, -found.normal.x, -found.normal.y, pt.distance, mu))
        return out
else:  # pragma: no cover - other pymunk versions: the public API
    def _deepest(shapes, terrain) -> float:
        return min((p[4] for p in _contact_points(shapes, terrain)), default=math.inf)

    def _contact_points(shapes, terrain) -> list[tuple]:
        out = []
        for shape in shapes:
            shape.cache_bb()
            for other in terrain:
                cps = shape.shapes_collide(other)
                for pt in cps.points:
                    out.append((pt.point_a.x, pt.point_a.y, -cps.normal.x, -cps.normal.y, pt.distance,
                                shape.friction * other.friction))
        return out


def time_of_impact(body: pymunk.Body, cog0: tuple[float, float], angle0: float, target: float,
                   iterations: int = 24) -> bool:
    """Move ``body`` back along its straight sweep from (``cog0``, ``angle0``) to where it is now, to
    the last point where none of its shapes comes closer than ``target`` (a signed distance of the
    rounded shapes, negative when they overlap) to a static shape (bisection on the sweep fraction);
    True if it moved. A body already that close at the sweep's start goes back there: Box2D finds
    that impact at time 0 (the amphibian, created standing with its feet in the ground's skin)."""
    space = body.space
    shapes = [sh for sh in body.shapes if not sh.sensor]

    def too_deep() -> bool:
        for shape in shapes:
            for info in space.shape_query(shape):
                if info.shape.body.body_type == pymunk.Body.STATIC and any(
                        point.distance < target for point in info.contact_point_set.points):
                    return True
        return False

    c = body.local_to_world(body.center_of_gravity)
    cog1, angle1, origin1 = (c.x, c.y), body.angle, body.position

    def place(alpha: float) -> None:
        angle = angle0 + alpha * (angle1 - angle0)
        body.angle = angle
        r = body.center_of_gravity.rotated(angle)
        body.position = (cog0[0] + alpha * (cog1[0] - cog0[0]) - r.x,
                         cog0[1] + alpha * (cog1[1] - cog0[1]) - r.y)

    place(0.0)
    if too_deep():
        return True
    body.angle, body.position = angle1, origin1
    if not too_deep():
        return False
    lo, hi = 0.0, 1.0
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        place(mid)
        if too_deep():
            hi = mid
        else:
            lo = mid
    place(lo)
    return True
