"""The client SDK: ``TeacherClient`` asks a teacher daemon for tasks and reports episodes.

    with TeacherClient("my-run", connect="tcp/127.0.0.1:7447") as teacher:
        teacher.wait_until_ready(10)
        teacher.create(teacher="alp_gmm", space="stump_tracks", expert_knowledge="low", seed=0)
        task = teacher.sample_task()              # Task(id, params: np.ndarray, named: dict)
        ...                                       # run the episode in any environment
        teacher.report_episode(task, episodic_return, success=None, length=n_steps)

On a discrete curriculum (``space={"kind": "discrete", "n": 1000}``) a task is a level:
``task.level`` (and ``task.level_name`` on a named space), ``task.train`` (False: play it, report
it, take no gradient step), and a report may carry the learner's episode ``score=``.

A student that trains with a teacher needing its value estimates (SPDL) declares them with
``teacher.serve_value_estimator(fn)``: the daemon then asks, at each of the teacher's updates,
``fn(tasks, initial_obs)`` -> one expected return per task (see :meth:`TeacherClient.serve_value_estimator`).

Delivery guarantees: every request carries (client id, sequence number).  A request that gets no
answer (daemon restarting, network hiccup) is re-sent with the same sequence number until it is
acknowledged or ``retry_deadline`` passes; the daemon treats a re-sent request idempotently, so a
report is counted exactly once and a re-sent sample returns the same tasks.  One silence ends
sooner: while a daemon's liveliness token is visible, a request that keeps coming back at once with
no reply at all for ``unanswered_timeout`` seconds raises ``TeacherUnavailable`` naming the likely
causes (an ACL that refuses the query, a curriculum served under another namespace or root or by
no daemon here, a daemon older than the key); a request that times out (a busy daemon) and one
sent while no daemon is visible are retried until the deadline as before (then, when the session is
connected to nothing, ``BusUnreachable`` names the likely cause, found by probing the connect
endpoints: see :mod:`protocol.bus_errors`).  Reports are buffered
up to ``report_batch_size`` and sent as one batch (``flush()`` sends what is buffered; closing the
client flushes).  Error replies raise the matching :mod:`protocol.errors` exception.

Keys: ``create``, ``delete`` and ``snapshot`` go to the curriculum's ``admin`` key, everything else
to keys of the ``learner`` role (:meth:`protocol.keys.Keys.role`), so an ACL can let a learner train
without letting it delete.

A task whose episode will never be reported (cut by an early reset or the end of training) should
be released, ``teacher.release_task(task)``, so that it does not stay pending at the daemon; releases
are buffered and sent with the reports.  Closing the client releases the tasks it prefetched and
never handed out.  A task left pending (a crashed process) expires once the curriculum holds more
than the daemon's ``--max-pending`` pending tasks, oldest first.
"""

from __future__ import annotations

import logging
import time
import traceback
import uuid
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np
import zenoh

from .alive import DaemonWatch
from .buffered import BufferedTeacher
from .errors import ErrorCode, InternalError, TeacherError, TeacherUnavailable, error_for
from .keys import Keys, check_name
from .messages import (ControlRequest, CreateSpec, EpisodeReport, ErrorReply, ReleaseReply,
                       ReleaseRequest, ReportReply, ReportRequest, SampleReply, SampleRequest, StepBatch, StepRecord,
                       ValueReply, ValueRequest, WireTask, decode_reply, encode_info_request, unpack)
from .retry import attempts
from .bus_errors import Silence
from .session import DEFAULT_ENDPOINT, SessionOptions, config_dict, describe, open_session, session_config

log = logging.getLogger("tma.client")


class TeacherClient(BufferedTeacher):
    """A remote curriculum.  Not thread-safe: use one client per thread or process."""

    def __init__(
        self,
        curriculum: str,
        *,
        connect: str | Sequence[str] = DEFAULT_ENDPOINT,
        namespace: str | None = None,
        root: str = "tma",
        session: zenoh.Session | None = None,
        session_options: SessionOptions | None = None,
        client_id: str | None = None,
        request_timeout: float = 2.0,
        retry_deadline: float = 60.0,
        unanswered_timeout: float = 3.0,
        report_batch_size: int = 1,
        prefetch: int = 0,
    ):
        super().__init__(client_id or f"client-{uuid.uuid4().hex[:12]}", report_batch_size, prefetch)
        self.curriculum = check_name(curriculum, "curriculum name")
        connect = [connect] if isinstance(connect, str) else list(connect)
        self._options = session_options or SessionOptions(connect=connect, namespace=namespace)
        # a session the caller gave has an unknown config, unless the caller says it with session_options
        self._config_known = session is None or session_options is not None
        self._external_session = session
        self._session: zenoh.Session | None = session
        self.keys = Keys(root)
        self.request_timeout = request_timeout
        self.retry_deadline = retry_deadline
        self.unanswered_timeout = unanswered_timeout
        self._watch: DaemonWatch | None = None
        self._silence_watch: Silence | None = None
        self._queriers: dict[str, Any] = {}
        self._step_seq = 0
        self._names: tuple[str, ...] | None = None
        self._subscribers: list[Any] = []
        self._step_publisher: Any = None

    # ------------------------------------------------------------------------------ lifecycle

    def open(self) -> "TeacherClient":
        if self._session is None:
            self._session = open_session(self._options)
        return self

    def close(self, flush: bool = True) -> None:
        """Release the prefetched tasks never handed out and flush buffered reports and releases (unless
        ``flush=False``), then close the session if we opened it."""
        try:
            if flush and self._session is not None:
                self.release_prefetched()
                if self._buffer or self._releases:
                    self.flush()
        finally:
            for handle in [*self._subscribers, *self._queriers.values(), self._step_publisher]:
                if handle is not None:
                    try:
                        handle.undeclare()
                    except Exception:
                        pass
            self._subscribers, self._queriers, self._step_publisher = [], {}, None
            if self._watch is not None:
                self._watch.close()
                self._watch = None
            if self._session is not None and self._external_session is None:
                self._session.close()
            self._session = None
            self._silence_watch = None

    def __enter__(self) -> "TeacherClient":
        return self.open()

    def __exit__(self, exc_type: Any, *rest: Any) -> None:
        self.close(flush=exc_type is None)

    def wait_until_ready(self, timeout: float = 10.0) -> list[str]:
        """Block until a teacher daemon's liveliness token is visible; returns the daemon ids.

        Raises ``TeacherUnavailable`` at the deadline, a ``BusUnreachable`` naming the likely cause when
        this session is connected to nothing; and that after about a second when the listener's answer
        to a probe shows that retrying cannot help: the endpoint speaks TLS and this side does not, a
        wrong CA, a client certificate demanded or refused."""
        session = self._require_session()
        silence = self._silence()
        deadline = time.monotonic() + timeout
        while True:
            ids = [str(r.ok.key_expr).rsplit("/", 1)[-1]
                   for r in session.liveliness().get(self.keys.alive_teacher_any(), timeout=min(1.0, timeout))
                   if r.ok is not None]
            if ids:
                return sorted(ids)
            if silence is not None:
                silence.check()
            if time.monotonic() >= deadline:
                message = f"no teacher daemon became ready within {timeout:.1f} s ({describe(self._options)})"
                error = silence.error(message) if silence is not None else None
                raise error or TeacherUnavailable(
                    message + "; this session is connected but sees no daemon: one under another namespace or "
                    "root is invisible, and an ACL may hide it")
            time.sleep(0.05)

    # ------------------------------------------------------------------------------ control

    def create(self, teacher: str, space: str | Mapping[str, Any], expert_knowledge: str = "low", *,
               hyperparameters: Mapping[str, Any] | None = None, seed: int = 0, scale_reward: bool = False,
               rugged_seed: int | None = None, exist_ok: bool = True) -> dict[str, Any]:
        """Create the curriculum (or attach to it when it exists with the same config and ``exist_ok``)."""
        spec = CreateSpec(teacher=teacher, space=space if isinstance(space, str) else dict(space),
                          expert_knowledge=expert_knowledge, hyperparameters=dict(hyperparameters or {}),
                          seed=seed, scale_reward=scale_reward, rugged_seed=rugged_seed)
        reply = self._control(ControlRequest("create", spec, exist_ok), ("created", "space"))
        self._learn_space(reply)
        return reply

    def attach(self) -> dict[str, Any]:
        """Attach to an existing curriculum; returns its description."""
        return self.describe()

    def describe(self) -> dict[str, Any]:
        reply = self._control(ControlRequest("describe"), ("space", "teacher", "stats"))
        self._learn_space(reply)
        return reply

    def stats(self) -> dict[str, Any]:
        return self._control(ControlRequest("stats"), ("stats",))["stats"]

    def snapshot(self) -> str:
        """Ask the daemon to snapshot now; returns the digest of the curriculum's state."""
        return self._control(ControlRequest("snapshot"), ("digest",))["digest"]

    def delete(self) -> None:
        self._control(ControlRequest("delete"), ("deleted",))

    def daemon_info(self, daemon_id: str) -> dict[str, Any]:
        data = self._request(self.keys.daemon_info(daemon_id), encode_info_request())
        return decode_reply(data, "info", ("daemon_id", "curricula"))

    # ------------------------------------------------------------------------------ tasks

    def report_steps(self, records: Iterable[StepRecord | Mapping[str, Any]]) -> None:
        """Publish per-step records (for teachers that use them); not acknowledged, and never dropped:
        the put waits while zenoh's queue is full (zenoh's default drops a put that waits over 1 ms,
        which lost step batches on a loaded machine)."""
        items = [r if isinstance(r, StepRecord) else StepRecord(int(r["task_id"]), float(r["reward"]),
                                                                  bool(r["done"]), r.get("obs"))
                 for r in records]
        if not items:
            return
        if self._step_publisher is None:
            self._step_publisher = self._require_session().declare_publisher(
                self.keys.teacher(self.curriculum, "step"), congestion_control=zenoh.CongestionControl.BLOCK)
        self._step_publisher.put(StepBatch(self.client_id, self._step_seq, items).encode())
        self._step_seq += 1

    def subscribe_monitor(self, callback: Callable[[dict[str, Any]], None]) -> None:
        """Call ``callback`` with every monitor message (stats, teacher state, non-exploratory samples)."""
        def on_sample(sample: zenoh.Sample) -> None:
            try:
                callback(unpack(sample.payload.to_bytes()))
            except Exception:
                log.exception("monitor callback failed")
        self._subscribers.append(self._require_session().declare_subscriber(
            self.keys.teacher(self.curriculum, "monitor"), on_sample))

    def serve_value_estimator(self, fn: Callable[[np.ndarray, list[np.ndarray | None]], Sequence[float]]) -> None:
        """Answer the daemon's value queries for this client id (``<root>/v1/student/<client>/value``).

        ``fn(tasks, obs)`` gets the env parameters of finished episodes, an (n, d) array, and their
        initial observations (arrays, or None where the student sent no step records with ``obs``),
        and returns n finite expected returns (e.g. the critic's V of each initial state).  It runs
        on a zenoh thread, concurrently with the caller's own requests; make it thread-safe.  A
        failing ``fn`` is answered with an error, and the teacher falls back to average returns.
        """
        def on_query(query: zenoh.Query) -> None:
            try:
                request = ValueRequest.decode(query.payload.to_bytes() if query.payload is not None else b"")
                tasks = np.asarray(request.tasks, dtype=np.float64)
                obs = [None if o is None else np.asarray(o, dtype=np.float64) for o in request.obs]
                try:
                    values = [float(v) for v in np.asarray(fn(tasks, obs), dtype=np.float64).reshape(-1)]
                except Exception as exc:
                    raise InternalError(f"value estimator failed: {type(exc).__name__}: {exc}") from None
                if len(values) != len(tasks) or not all(np.isfinite(values)):
                    raise InternalError(f"value estimator returned {len(values)} values for {len(tasks)} tasks "
                                        "(or non-finite ones)")
                query.reply(query.key_expr, ValueReply(values).encode())
            except TeacherError as exc:
                query.reply_err(ErrorReply(exc.code, exc.message).encode())
            except Exception as exc:
                log.error("value query failed\n%s", traceback.format_exc().rstrip())
                query.reply_err(ErrorReply(ErrorCode.INTERNAL, f"{type(exc).__name__}: {exc}").encode())
        self._subscribers.append(self._require_session().declare_queryable(
            self.keys.student(self.client_id, "value"), on_query))

    # ------------------------------------------------------------------------------ transport

    def _send_sample(self, seq: int, n: int) -> list[WireTask]:
        payload = SampleRequest(self.client_id, seq, n).encode()
        return SampleReply.decode(self._request(self.keys.teacher(self.curriculum, "sample"), payload)).tasks

    def _send_report(self, seq: int, reports: list[EpisodeReport]) -> None:
        payload = ReportRequest(self.client_id, seq, reports).encode()
        ReportReply.decode(self._request(self.keys.teacher(self.curriculum, "report"), payload))

    def _send_release(self, task_ids: list[int]) -> int:
        payload = ReleaseRequest(self.client_id, task_ids).encode()
        return ReleaseReply.decode(self._request(self.keys.teacher(self.curriculum, "release"), payload)).released

    def _require_session(self) -> zenoh.Session:
        if self._session is None:
            raise RuntimeError("the client is not open: use 'with TeacherClient(...)' or call open()")
        return self._session

    def _space_names(self) -> tuple[str, ...]:
        if self._names is None:
            self.describe()
        return self._names  # type: ignore[return-value]

    def _learn_space(self, reply: Mapping[str, Any]) -> None:
        space = reply["space"]
        # a discrete space (levels) has no dims: its tasks are one value, the level
        self._names = tuple(d["name"] for d in space["dims"]) if "dims" in space else ("level",)

    def _control(self, request: ControlRequest, required: Sequence[str]) -> dict[str, Any]:
        data = self._request(self.keys.teacher(self.curriculum, request.key_op), request.encode())
        return decode_reply(data, request.op, required)

    def _request(self, key: str, payload: bytes) -> bytes:
        """One request/reply, re-sent until answered or the retry deadline passes (or, see the module
        doc, until it has gone unanswered for ``unanswered_timeout`` while a daemon is alive)."""
        querier = self._queriers.get(key)
        if querier is None:
            # No consolidation: the first reply is the answer, taken as it comes. zenoh's default
            # holds replies back until the query ends, i.e. until the server drops it: a server
            # that keeps it (a log record holding a traceback of its frames) would be heard only
            # at the timeout.
            querier = self._queriers[key] = self._require_session().declare_querier(
                key, timeout=self.request_timeout, consolidation=zenoh.ConsolidationMode.NONE)
        if self._watch is None:
            self._watch = DaemonWatch(self._require_session(), self.keys)
        last_problem = "no daemon answered"
        silent_since: float | None = None  # start of the current run of at-once empty answers
        # A daemon's token appearing (a restart) ends the pause: the next try comes at once.
        for _ in attempts(self.retry_deadline, delay=0.02, max_delay=0.5, wake=self._watch.appeared):
            sent = time.monotonic()
            reply = next(iter(querier.get(payload=payload)), None)
            if reply is None:
                # Back at once with nothing: no queryable took the query (zenoh drops a query an ACL
                # refuses the same way).  Back after the timeout: a queryable exists but is busy.
                now, alive = time.monotonic(), self._watch.alive()
                if not alive or now - sent >= self.request_timeout / 2:
                    silent_since = None
                    continue
                silent_since = sent if silent_since is None else silent_since
                if now - silent_since >= self.unanswered_timeout:
                    raise TeacherUnavailable(_unanswered(key, now - silent_since, alive))
                continue
            if reply.ok is not None:
                return reply.ok.payload.to_bytes()
            error = _decode_error(reply.err.payload.to_bytes())
            if error is not None:
                raise error
            silent_since = None
            last_problem = f"transport error: {reply.err.payload.to_bytes()[:200]!r}"
        if silent_since is not None and self._watch.alive():
            raise TeacherUnavailable(_unanswered(key, time.monotonic() - silent_since, self._watch.alive()))
        message = f"{key}: {last_problem} within {self.retry_deadline:.1f} s ({describe(self._options)})"
        silence = self._silence()
        raise (silence.error(message) if silence is not None else None) or TeacherUnavailable(message)

    def _silence(self) -> Silence | None:
        """Says why this session hears nothing (None for a session the caller gave without its options)."""
        if self._silence_watch is None and self._config_known:
            self._silence_watch = Silence(self._require_session(), config_dict(session_config(self._options)))
        return self._silence_watch


def _unanswered(key: str, seconds: float, alive: Sequence[str]) -> str:
    return (f"{key}: no reply at all for {seconds:.1f} s although teacher daemon(s) {', '.join(alive)} "
            "are alive. Likely causes: access denied by an ACL (zenoh drops a refused query without a "
            "reply), the wrong namespace or root (the curriculum's daemon is elsewhere), or no daemon "
            "serving that key (the curriculum or daemon id lives on another daemon, or the daemon "
            "predates this key)")


def _decode_error(data: bytes) -> TeacherError | None:
    """The protocol error in an error reply, or None for zenoh's own errors (e.g. 'Timeout')."""
    try:
        error = ErrorReply.decode(data)
    except TeacherError:
        return None
    return error_for(error.code, error.message)


__all__ = ["TeacherClient", "BufferedTeacher", "ErrorCode"]
