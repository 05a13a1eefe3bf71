"""The teacher daemon: many named curricula behind protocol v1 on a zenoh session.

This is the only place where teacher algorithms meet the bus.  Per request the daemon decodes and
validates the message, checks it against the curriculum (nothing changes on a bad request), writes
the event to the curriculum's append-only log, applies it, and only then replies.  On start it
restores every curriculum of its state directory from the latest snapshot plus the log after it.

Tasks never reported leave ``pending`` by events too: a client's ``release`` of tasks whose
episodes it cut short, and, after a sample leaves more than ``max_pending`` tasks pending (a crashed
client's tasks), an ``expire`` event for the oldest.  Both are logged, so a replay needs no policy.

Concurrency: zenoh may call handlers from several threads; one lock serialises every state change,
so events are applied in exactly the order they are logged. A report that would make its teacher
wait for a deferred result (a model fit or training step still running in the fit worker) is held
back off the lock and applied once the result is ready (:mod:`teacher_service.held_reports`), so
the daemon never stands still for one.

Value estimates (SPDL): when a teacher publishes a value request after an event, a background
thread asks the student that sent the event (``<root>/v1/student/<client>/value``, each query
bounded by ``value_timeout_s``, retried within it while no student is reachable), never holding
the lock while it waits, then logs the answer (or that none came) as a ``values`` event and
applies it, so a replay needs no student.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import queue
import threading
import time
import uuid
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any, Callable

import zenoh

from protocol.errors import (BadRequest, CurriculumExists, ErrorCode, InternalError, InvalidConfig, TeacherError,
                             UnknownCurriculum, UnknownTask, UnknownTeacher)
from protocol.keys import Keys, check_name
from protocol.messages import (MAX_BATCH, ControlRequest, CreateSpec, ErrorReply, MonitorMessage, ReleaseReply,
                               ReleaseRequest, ReportReply, ReportRequest, SampleReply, SampleRequest, StepBatch,
                               ValueReply, ValueRequest, WireTask, decode_info_request, encode_reply)
from protocol.session import SessionOptions, open_session

from .curriculum import Curriculum, CurriculumConfigError, UnknownTaskError
from .held_reports import HeldReports
from .store import CurriculumStore, DaemonStore
from .teachers.registry import TEACHERS
from .teachers.torch_utils import torch_available

MAX_VALUE_CLIENTS = 4  # students asked in turn for one value request
VALUE_FLOATS_PER_QUERY = 200_000  # keeps a value query well under the payload limit
FIT_WORKER_NICENESS = 5
CLIENT_ACTIVE_S = 10.0  # a client counts as active in monitor messages this long after its last request
DEFAULT_MAX_PENDING = 10_000  # pending (sampled, unreported) tasks per curriculum; beyond, the oldest expire

log = logging.getLogger("tma.teacher.daemon")


class _Hosted:
    """A curriculum with its store (None when the daemon runs without a state directory)."""

    def __init__(self, curriculum: Curriculum, store: CurriculumStore | None):
        self.curriculum = curriculum
        self.store = store
        self.events_since_snapshot = 0
        self.faulted: str | None = None
        self.monitored_episodes = 0  # episodes already covered by a monitor message's reports
        self.clients_seen: dict[str, float] = {}  # client id -> monotonic time of its last request

    def record(self, event: dict[str, Any]) -> Any:
        if self.store is not None:
            self.store.append(event)
        self.events_since_snapshot += 1
        try:
            return self.curriculum.apply(event)
        except Exception as exc:  # a teacher bug: state may be half-updated, so stop serving it
            self.faulted = f"{type(exc).__name__}: {exc}"
            log.exception("curriculum %s faulted while applying %s", self.curriculum.name, event.get("op"))
            raise InternalError(f"curriculum {self.curriculum.name!r} faulted: {self.faulted}") from None

    def snapshot(self) -> None:
        if self.store is not None and self.events_since_snapshot:
            self.store.snapshot(self.curriculum.state_dict())
        self.events_since_snapshot = 0


class TeacherDaemon:
    def __init__(
        self,
        session: SessionOptions,
        state_dir: str | Path | None,
        daemon_id: str | None = None,
        root: str = "tma",
        fsync: str = "never",
        snapshot_every: int = 5_000,
        snapshot_interval_s: float = 60.0,
        monitor_interval_s: float = 5.0,
        monitor_samples: int = 10,
        fit_workers: int = 1,
        value_timeout_s: float = 2.0,
        max_pending: int = DEFAULT_MAX_PENDING,
    ):
        self.options = session
        self.keys = Keys(root)
        self.daemon_id = check_name(daemon_id or f"teacher-{uuid.uuid4().hex[:8]}", "daemon id")
        self.store = DaemonStore(Path(state_dir), fsync) if state_dir is not None else None
        self.snapshot_every = snapshot_every
        self.snapshot_interval_s = snapshot_interval_s
        self.monitor_interval_s = monitor_interval_s
        self.monitor_samples = monitor_samples
        if max_pending < 1:
            raise ValueError(f"max_pending must be >= 1, got {max_pending}")
        # Tasks whose episodes were abandoned without a release (a crashed worker) would otherwise stay
        # pending forever: past this many pending tasks the oldest expire, by a logged "expire" event.
        self.max_pending = max_pending
        self.curricula: dict[str, _Hosted] = {}
        self.faulted_on_restore: dict[str, str] = {}
        self.bad_step_batches = 0
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._session: zenoh.Session | None = None
        self._declared: list[Any] = []
        self._publishers: dict[str, Any] = {}
        self._names_by_key: dict[str, str] = {}
        self._background: threading.Thread | None = None
        self.started_at = time.time()
        # Teachers' model fits (GMM refits) run here, off the request path; 0 runs them inline.
        self.fit_workers = fit_workers
        self._fit_pool: ProcessPoolExecutor | None = None
        self._torch_worker_warm = False
        # Value queries to students, made by one background thread off the lock.
        self.value_timeout_s = value_timeout_s
        self._value_jobs: queue.Queue = queue.Queue()
        self._values_asked: dict[str, int] = {}  # curriculum -> update id already queued
        self._value_thread: threading.Thread | None = None
        self._held: HeldReports | None = None  # reports waiting for a deferred result, off the lock

    # ------------------------------------------------------------------------------ lifecycle

    def start(self) -> "TeacherDaemon":
        if self.fit_workers > 0:
            self._fit_pool = ProcessPoolExecutor(self.fit_workers, mp_context=multiprocessing.get_context("spawn"),
                                                 initializer=_init_fit_worker, initargs=(os.getpid(),))
            self._fit_pool.submit(_warm_up_fit_worker)  # import sklearn now, not at the first refit
        self._restore()
        self._held = HeldReports()
        self._session = open_session(self.options)
        s, k = self._session, self.keys
        self._declared = [
            s.declare_queryable(k.teacher_any("control"), self._guard(self._on_control)),
            s.declare_queryable(k.teacher_any("sample"), self._guard(self._on_sample)),
            s.declare_queryable(k.teacher_any("report"), self._guard(self._on_report, pass_query=True)),
            s.declare_queryable(k.teacher_any("release"), self._guard(self._on_release)),
            s.declare_queryable(k.daemon_info(self.daemon_id), self._guard(self._on_info)),
            s.declare_subscriber(k.teacher_any("step"), self._on_steps),
        ]
        # Declared last: once a client sees the token, every queryable above is in place.
        self._declared.append(s.liveliness().declare_token(k.alive_teacher(self.daemon_id)))
        self._background = threading.Thread(target=self._background_loop, name="tma-monitor", daemon=True)
        self._background.start()
        # A value request a restored teacher still waits for is asked at its next event (the
        # students have reconnected by then), like any new one.
        self._value_thread = threading.Thread(target=self._value_loop, name="tma-values", daemon=True)
        self._value_thread.start()
        log.info("daemon %s serving %d curricula (listen=%s, namespace=%s, state=%s)", self.daemon_id,
                 len(self.curricula), list(self.options.listen), self.options.namespace,
                 self.store.root if self.store else "in memory")
        return self

    def stop(self) -> None:
        """Undeclare everything, snapshot every curriculum and close the session (idempotent)."""
        self._stop.set()
        if self._held is not None:
            self._held.close()
        if self._background is not None:
            self._background.join(timeout=5)
            self._background = None
        if self._value_thread is not None:
            self._value_jobs.put(None)
            self._value_thread.join(timeout=self.value_timeout_s + 5)
            self._value_thread = None
        for declared in [*self._publishers.values(), *reversed(self._declared)]:
            try:
                declared.undeclare()
            except Exception:  # already gone with the session
                pass
        self._declared = []
        self._publishers = {}
        with self._lock:
            for hosted in self.curricula.values():
                if hosted.faulted is None:
                    hosted.snapshot()
                if hosted.store is not None:
                    hosted.store.close()
        if self._session is not None:
            self._session.close()
            self._session = None
        if self._fit_pool is not None:
            self._fit_pool.shutdown(wait=False, cancel_futures=True)
            self._fit_pool = None
        log.info("daemon %s stopped", self.daemon_id)

    def __enter__(self) -> "TeacherDaemon":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    def wait(self, timeout: float | None = None) -> bool:
        return self._stop.wait(timeout)

    def request_stop(self) -> None:
        self._stop.set()

    def _restore(self) -> None:
        if self.store is None:
            return
        for name in self.store.existing():
            store = self.store.curriculum(name)
            try:
                curriculum = self._build(name, CreateSpec.from_wire(store.read_config()))
                state, events = store.load()
                if state is not None:
                    curriculum.load_state_dict(state)
                for event in events:
                    curriculum.apply(event)
            except Exception as exc:  # never refuse to start because one curriculum is damaged
                store.close()
                self.faulted_on_restore[name] = f"{type(exc).__name__}: {exc}"
                log.exception("could not restore curriculum %s; it is not served", name)
                continue
            self.curricula[name] = _Hosted(curriculum, store)
            log.info("restored curriculum %s: %d events replayed, %d episodes", name, len(events),
                     curriculum.episodes)

    # ------------------------------------------------------------------------------ handlers

    def _guard(self, handler: Callable[..., bytes | None], pass_query: bool = False) -> Callable[[zenoh.Query], None]:
        """A zenoh callback answering with ``handler(key, payload)`` (``pass_query``: also the query,
        for a handler that may answer later)."""
        def callback(query: zenoh.Query) -> None:
            key = query.key_expr  # each access builds a new object: read it once
            payload = query.payload
            raw = payload.to_bytes() if payload is not None else b""
            self._answer(query, key, (lambda: handler(key, raw, query)) if pass_query else (lambda: handler(key, raw)))
        return callback

    @staticmethod
    def _answer(query: zenoh.Query, key: zenoh.KeyExpr, produce: Callable[[], bytes | None]) -> None:
        """Reply with what ``produce()`` returns (None: it will be answered later), or its error."""
        try:
            reply = produce()
            if reply is not None:
                query.reply(key, reply)
        except TeacherError as exc:
            query.reply_err(ErrorReply(exc.code, exc.message).encode())
        except Exception as exc:
            log.exception("internal error on %s", key)
            query.reply_err(ErrorReply(ErrorCode.INTERNAL, f"{type(exc).__name__}: {exc}").encode())

    def _hosted(self, key: zenoh.KeyExpr) -> _Hosted:
        name = self._curriculum_name(str(key))
        hosted = self.curricula.get(name)
        if hosted is None:
            if name in self.faulted_on_restore:
                raise InternalError(f"curriculum {name!r} could not be restored: {self.faulted_on_restore[name]}")
            raise UnknownCurriculum(f"no curriculum named {name!r} on daemon {self.daemon_id}")
        if hosted.faulted is not None:
            raise InternalError(f"curriculum {name!r} is faulted: {hosted.faulted}")
        return hosted

    def _curriculum_name(self, key: str) -> str:
        name = self._names_by_key.get(key)
        if name is None:
            if len(self._names_by_key) > 4096:  # bounded: keys come from the network
                self._names_by_key.clear()
            name = self._names_by_key[key] = self.keys.curriculum_of(key)
        return name

    def _on_sample(self, key: zenoh.KeyExpr, payload: bytes) -> bytes:
        request = SampleRequest.decode(payload)
        with self._lock:
            hosted = self._hosted(key)
            hosted.clients_seen[request.client] = time.monotonic()
            tasks, event = hosted.curriculum.sample_event(request.client, request.seq, request.n)
            if event is not None:
                tasks = hosted.record(event)
                expire = hosted.curriculum.expire_event(self.max_pending, [tid for tid, _ in tasks])
                if expire is not None:
                    first = hosted.curriculum.expired == 0
                    hosted.record(expire)
                    log.log(logging.WARNING if first else logging.DEBUG,
                            "curriculum %s: more than %d tasks pending, the oldest expire (%d so far); "
                            "unreported tasks should be released", hosted.curriculum.name, self.max_pending,
                            hosted.curriculum.expired)
                self._maybe_snapshot(hosted)
        return SampleReply([WireTask(tid, params) for tid, params in tasks]).encode()

    def _on_report(self, key: zenoh.KeyExpr, payload: bytes, query: zenoh.Query | None = None) -> bytes | None:
        """Apply a report; with ``query``, a report whose install would wait for a deferred result
        is held back instead (:mod:`teacher_service.held_reports`) and answered when it is ready."""
        request = ReportRequest.decode(payload)
        with self._lock:
            hosted = self._hosted(key)
            hosted.clients_seen[request.client] = time.monotonic()
            if query is not None and self._held is not None:
                result = hosted.curriculum.teacher.blocking_result(len(request.reports))
                if result is not None:
                    self._held.hold(result, lambda: self._answer(query, key, lambda: self._on_report(key, payload)))
                    return None
            try:
                event = hosted.curriculum.report_event(request.client, request.seq, request.reports)
            except UnknownTaskError as exc:
                raise UnknownTask(str(exc)) from None
            if event is None:
                return ReportReply(request.seq, 0, True).encode()
            hosted.record(event)
            self._maybe_snapshot(hosted)
            self._maybe_ask_values(hosted, [request.client])
        return ReportReply(request.seq, len(request.reports), False).encode()

    def _on_release(self, key: zenoh.KeyExpr, payload: bytes) -> bytes:
        """Release tasks a client will never report; those no longer pending are skipped (idempotent)."""
        request = ReleaseRequest.decode(payload)
        with self._lock:
            hosted = self._hosted(key)
            hosted.clients_seen[request.client] = time.monotonic()
            try:
                event = hosted.curriculum.release_event(request.client, request.task_ids)
            except UnknownTaskError as exc:
                raise UnknownTask(str(exc)) from None
            if event is None:
                return ReleaseReply(0).encode()
            hosted.record(event)
            self._maybe_snapshot(hosted)
        return ReleaseReply(len(event["task_ids"])).encode()

    def _on_control(self, key: zenoh.KeyExpr, payload: bytes) -> bytes:
        request = ControlRequest.decode(payload)
        if request.op == "create":
            _import_extras(request.create.teacher)
        name = self.keys.curriculum_of(str(key))
        try:
            check_name(name, "curriculum name")
        except ValueError as exc:
            raise BadRequest(str(exc)) from None
        with self._lock:
            if request.op == "create":
                return self._create(name, request.create, request.exist_ok)
            hosted = self._hosted(key)
            if request.op == "describe":
                return encode_reply(hosted.curriculum.describe())
            if request.op == "stats":
                return encode_reply({"stats": hosted.curriculum.stats()})
            if request.op == "snapshot":
                hosted.snapshot()
                return encode_reply({"digest": hosted.curriculum.digest(),
                                     "events": hosted.curriculum.events_applied})
            if request.op == "delete":
                del self.curricula[name]
                if hosted.store is not None:
                    hosted.snapshot()
                    hosted.store.close()
                    self.store.retire(name)
                self._publishers.pop(name, None)
                return encode_reply({"deleted": True})
        raise BadRequest(f"unsupported control op {request.op!r}")  # unreachable: decode checks ops

    def _create(self, name: str, spec: CreateSpec, exist_ok: bool) -> bytes:
        try:
            curriculum = self._build(name, spec)
        except CurriculumConfigError as exc:
            raise (UnknownTeacher if exc.unknown_teacher else InvalidConfig)(str(exc)) from None
        existing = self.curricula.get(name)
        if existing is not None or name in self.faulted_on_restore:
            if existing is not None and exist_ok and existing.curriculum.spec == spec:
                return encode_reply({"created": False, **existing.curriculum.describe()})
            raise CurriculumExists(f"curriculum {name!r} already exists"
                                   + ("" if existing is None or existing.curriculum.spec == spec
                                      else " with a different configuration"))
        store = None
        if self.store is not None:
            store = self.store.curriculum(name)
            store.create(spec.to_wire())
        self.curricula[name] = _Hosted(curriculum, store)
        log.info("created curriculum %s: teacher=%s space=%s ek=%s seed=%d", name, spec.teacher,
                 curriculum.space.name, spec.expert_knowledge, spec.seed)
        return encode_reply({"created": True, **curriculum.describe()})

    def ensure_curriculum(self, name: str, spec: CreateSpec) -> bool:
        """Create ``name`` unless it exists (restored from the state dir); True if created."""
        check_name(name, "curriculum name")
        with self._lock:
            existing = self.curricula.get(name)
            if existing is not None:
                if existing.curriculum.spec != spec:
                    log.warning("curriculum %s exists with another configuration; keeping the existing one", name)
                return False
            self._create(name, spec, exist_ok=True)
            return True

    def _build(self, name: str, spec: CreateSpec) -> Curriculum:
        curriculum = Curriculum(name, spec)
        if self._fit_pool is not None:
            curriculum.teacher.fit_executor = self._fit_pool
            if "torch" in curriculum.teacher.requires and not self._torch_worker_warm:
                try:
                    self._fit_pool.submit(_warm_up_torch_worker)  # import torch there before the first step
                    self._torch_worker_warm = True
                except Exception:  # a broken pool: the teacher's steps then run inline
                    log.exception("could not warm up a fit worker")
        return curriculum

    def _on_info(self, key: zenoh.KeyExpr, payload: bytes) -> bytes:
        decode_info_request(payload)
        with self._lock:
            curricula = sorted(self.curricula)
        return encode_reply({
            "daemon_id": self.daemon_id, "protocol": 1, "pid": os.getpid(), "started_at": self.started_at,
            "curricula": curricula, "faulted": sorted(self.faulted_on_restore),
            "teachers": sorted(TEACHERS), "persistent": self.store is not None,
        })

    def _on_steps(self, sample: zenoh.Sample) -> None:
        try:
            batch = StepBatch.decode(sample.payload.to_bytes())
            with self._lock:
                hosted = self._hosted(sample.key_expr)
                hosted.record({"op": "steps", "client": batch.client, "seq": batch.seq,
                               "records": [r.to_wire() for r in batch.records]})
                self._maybe_ask_values(hosted, [batch.client])
        except TeacherError as exc:
            self.bad_step_batches += 1
            log.warning("dropped a step batch on %s: %s", sample.key_expr, exc)
        except Exception:
            self.bad_step_batches += 1
            log.exception("internal error on step batch %s", sample.key_expr)

    # ------------------------------------------------------------------------------ value estimates

    def _maybe_ask_values(self, hosted: _Hosted, clients: list[str]) -> None:
        """With the lock held, after an event: queue the teacher's new value request, if any."""
        curriculum = hosted.curriculum
        if not curriculum.teacher.needs_steps or hosted.faulted is not None:
            return
        pending = curriculum.teacher.value_request()
        if pending is None or self._values_asked.get(curriculum.name) == pending["update"]:
            return
        self._values_asked[curriculum.name] = pending["update"]
        self._value_jobs.put((hosted, curriculum.value_request(), clients[:MAX_VALUE_CLIENTS]))

    def _value_loop(self) -> None:
        while True:
            job = self._value_jobs.get()
            if job is None or self._stop.is_set():
                return
            hosted, request, clients = job
            try:
                values, client = self._ask_values(hosted.curriculum.name, request, clients)
                with self._lock:
                    name = hosted.curriculum.name
                    if self.curricula.get(name) is not hosted or hosted.faulted is not None:
                        continue
                    current = hosted.curriculum.teacher.value_request()
                    if current is None or current["update"] != request["update"]:
                        continue  # the teacher stopped waiting (it fell back to average returns)
                    hosted.record({"op": "values", "update": request["update"], "values": values, "client": client})
                    self._maybe_snapshot(hosted)
                    self._maybe_ask_values(hosted, clients)
            except Exception:
                log.exception("value estimates for curriculum %s failed", hosted.curriculum.name)

    def _ask_values(self, name: str, request: dict[str, Any], clients: list[str]) -> tuple[list[float] | None,
                                                                                        str | None]:
        """Ask ``clients`` in turn (chunked queries, each bounded by the timeout); the first full answer."""
        session = self._session
        tasks = request["tasks"].tolist()
        obs = [None if o is None else [float(v) for v in o] for o in request["obs"]]
        width = max([len(tasks[0])] + [len(o) for o in obs if o is not None])
        chunk = max(1, min(MAX_BATCH, VALUE_FLOATS_PER_QUERY // (width + 1)))
        for client in clients:
            if session is None or self._stop.is_set():
                break
            values: list[float] = []
            for start in range(0, len(tasks), chunk):
                payload = ValueRequest(name, request["update"], tasks[start:start + chunk],
                                       obs[start:start + chunk]).encode()
                answer = self._value_query(session, self.keys.student(client, "value"), payload,
                                           len(tasks[start:start + chunk]))
                if answer is None:
                    break
                values.extend(answer)
            else:
                return values, client
        return None, None

    def _value_query(self, session: zenoh.Session, key: str, payload: bytes, expected: int) -> list[float] | None:
        """One answer within ``value_timeout_s``; while nobody serves ``key`` (a query then ends at once
        with no reply, e.g. a student still reconnecting) it is asked again until the time is up."""
        deadline = time.monotonic() + self.value_timeout_s
        try:
            while not self._stop.is_set():
                for reply in session.get(key, payload=payload, timeout=max(0.05, deadline - time.monotonic())):
                    if reply.ok is None:
                        log.warning("value query %s answered with an error: %r", key,
                                    reply.err.payload.to_bytes()[:200])
                        return None
                    values = ValueReply.decode(reply.ok.payload.to_bytes()).values
                    if len(values) != expected:
                        log.warning("value query %s: %d values for %d tasks", key, len(values), expected)
                        return None
                    return values
                if time.monotonic() + 0.1 >= deadline:
                    break
                time.sleep(0.1)
        except TeacherError as exc:
            log.warning("value query %s: bad reply: %s", key, exc)
        return None

    # ------------------------------------------------------------------------------ background

    def _maybe_snapshot(self, hosted: _Hosted) -> None:
        if hosted.events_since_snapshot >= self.snapshot_every:
            hosted.snapshot()

    def _background_loop(self) -> None:
        last_snapshot = time.monotonic()
        while not self._stop.wait(self.monitor_interval_s):
            try:
                self._publish_monitor()
                if time.monotonic() - last_snapshot >= self.snapshot_interval_s:
                    with self._lock:
                        for hosted in self.curricula.values():
                            if hosted.faulted is None:
                                hosted.snapshot()
                    last_snapshot = time.monotonic()
            except Exception:
                log.exception("monitor/snapshot tick failed")

    def _publish_monitor(self) -> None:
        session = self._session
        if session is None:
            return
        active_after = time.monotonic() - max(CLIENT_ACTIVE_S, 2 * self.monitor_interval_s)
        with self._lock:
            messages = []
            for name, hosted in self.curricula.items():
                if hosted.faulted is not None:
                    continue
                c = hosted.curriculum
                hosted.clients_seen = {k: t for k, t in hosted.clients_seen.items() if t >= active_after}
                reports = c.reports_since(hosted.monitored_episodes)
                hosted.monitored_episodes = c.episodes
                messages.append((name, MonitorMessage(
                    curriculum=name, time=time.time(), stats=c.stats(), teacher=c.teacher.describe(),
                    samples=c.non_exploratory_samples(self.monitor_samples), daemon=self.daemon_id,
                    interval=self.monitor_interval_s, reports=reports, clients_active=len(hosted.clients_seen),
                ).encode()))
        for name, payload in messages:
            publisher = self._publishers.get(name)
            if publisher is None:
                publisher = self._publishers[name] = session.declare_publisher(self.keys.teacher(name, "monitor"))
            publisher.put(payload)


def _warm_up_fit_worker() -> None:
    from .teachers import gmm  # noqa: F401  (imports scikit-learn in the worker)


def _init_fit_worker(daemon_pid: int) -> None:
    """Runs in every fit worker: neural teachers' steps use one torch thread there (torch_utils), and
    the worker yields the CPU to the daemon's request handling (a lower scheduling priority)."""
    from .teachers.torch_utils import mark_fit_worker

    mark_fit_worker()
    try:
        os.nice(FIT_WORKER_NICENESS)
    except (AttributeError, OSError):  # not on this platform, or not allowed
        pass
    # The daemon's pid is passed in: it may already be gone by the time this worker has started.
    threading.Thread(target=_exit_with_parent, args=(daemon_pid,), name="tma-parent-watch", daemon=True).start()


def _exit_with_parent(parent: int) -> None:
    """A daemon killed with SIGKILL cannot shut its pool down: its workers notice and exit."""
    while os.getppid() == parent:
        time.sleep(0.5)
    os._exit(0)


def _warm_up_torch_worker() -> None:
    from .teachers.torch_utils import fit_worker_threads

    if torch_available():
        fit_worker_threads()


def _import_extras(teacher: str) -> None:
    """Import a teacher's optional extras (torch: seconds the first time) before taking the lock."""
    cls = TEACHERS.get(teacher)
    if cls is not None and "torch" in cls.requires:
        torch_available()
