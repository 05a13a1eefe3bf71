"""Property-based fuzzing of every endpoint of the bus, each served by a real process.

Endpoints: the teacher daemon's ``sample``, ``report``, ``release``, ``control`` and ``admin``
queryables and its ``step`` subscriber; an env worker's ``spec``, ``reset`` and ``step``; a
student's ``value`` endpoint (a ``TeacherClient`` serving a value estimator, the daemon's side of
SPDL).  Cases: random bytes, random msgpack values and near-valid messages (one field dropped,
added, or given a value certainly wrong for it, or the version changed).  For every case: exactly
one error reply carrying a client-side protocol error code (never INTERNAL, never an accepted
request), and the process stays up.  For every test, afterwards: no state changed (the daemon's
curriculum digest, stats and list of curricula; the env worker's envs go on with exactly the
trajectory an unfuzzed run gives; the value estimator was never called by a fuzzed request) and
a good request is answered as before.  A step batch is a put, so it has no reply: every fuzzed one
must be logged by the daemon as dropped.

Each test runs 300 cases per endpoint in the default suite and 10,000 under ``-m slow``.
"""

from __future__ import annotations

import subprocess
import sys
import time
import uuid
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from protocol import Keys, SessionOptions, TeacherClient, open_session
from protocol.errors import ErrorCode
from protocol.messages import ErrorReply, ValueReply, ValueRequest
from protocol.service_process import free_tcp_port
from teacher_service.launcher import DaemonProcess

HERE = Path(__file__).parent
EXAMPLES = [pytest.param(300, id="300"), pytest.param(10_000, id="10000", marks=pytest.mark.soak)]
DECODE_ERRORS = (ErrorCode.BAD_REQUEST, ErrorCode.VERSION_MISMATCH)


PER_EXAMPLE = 10  # cases per hypothesis example: drawing them in lists of 10 costs a third as much per case


def fuzz(cases: int, strategy, check) -> int:
    """Run ``check(case)`` on ``cases`` cases of ``strategy`` (deterministically: the same cases every run),
    drawn as ``cases / PER_EXAMPLE`` hypothesis examples; returns how many ran."""
    ran = 0

    @settings(max_examples=max(1, cases // PER_EXAMPLE), deadline=None, suppress_health_check=list(HealthCheck),
              derandomize=True, database=None)
    @given(st.lists(strategy, min_size=PER_EXAMPLE, max_size=PER_EXAMPLE))
    def run(batch):
        nonlocal ran
        for case in batch:
            ran += 1
            check(case)

    run()
    return ran


# ------------------------------------------------------------------------------------ strategies

ints = st.integers(min_value=-(2**63), max_value=2**64 - 1)  # what msgpack can encode
msgpack_values = st.recursive(
    st.none() | st.booleans() | ints | st.floats()
    | st.text(max_size=20) | st.binary(max_size=20),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=8), inner, max_size=5),
    max_leaves=20,
)
negative = st.integers(min_value=-(2**63), max_value=-1)
too_big = st.integers(min_value=2**63, max_value=2**64 - 1)
not_a_list = ints | st.text(max_size=5) | st.none() | st.floats() | st.dictionaries(st.text(max_size=3), ints, max_size=2)

# Values certainly wrong for each field, by name (type, bounds, pattern), for every endpoint.
WRONG = {
    "client": st.sampled_from(["", "a/b", "*", "$x", "x" * 65, ".hidden"]) | ints | st.none() | st.lists(ints),
    "seq": negative | too_big | st.text(max_size=5) | st.floats() | st.just(True),
    "n": st.integers(min_value=-(2**63), max_value=0) | st.integers(min_value=4097, max_value=2**64 - 1)
    | st.text(max_size=5) | st.just(False),
    "reports": st.just([]) | ints | st.lists(ints, min_size=1, max_size=3) | st.text(max_size=5),
    "task_ids": st.just([]) | not_a_list | st.lists(negative | too_big, min_size=1, max_size=3)
    | st.just([7, 7]) | st.lists(st.text(max_size=3), min_size=1, max_size=2),
    "records": st.just([]) | not_a_list | st.lists(ints, min_size=1, max_size=3)
    | st.just([{"task_id": 1, "reward": float("nan"), "done": False}])
    | st.just([{"task_id": -1, "reward": 0.0, "done": False}]),
    "op": st.text(max_size=10).filter(lambda s: s not in ("create", "describe", "stats", "delete", "snapshot"))
    | ints,
    "create": ints | st.text(max_size=5) | st.none() | st.fixed_dictionaries({"teacher": ints}),
    "v": ints.filter(lambda v: v != 1) | st.text(max_size=3) | st.none(),
    # env worker: 2 envs, 4 actions each (32 bytes of float32)
    "seeds": st.just([]) | not_a_list | st.lists(negative | too_big, min_size=2, max_size=2)
    | st.just([0, 0, 0]) | st.just([0]),
    "tasks": st.just([]) | not_a_list | st.lists(ints, min_size=2, max_size=2) | st.just([None, None, None])
    | st.just([{"": 1.0}, None]) | st.just([{"stump_height": float("nan")}, None]),
    "actions": not_a_list | st.lists(st.floats(), max_size=8)
    | st.builds(lambda n: {"shape": [2, 4], "data": bytes(n)}, st.integers(0, 64).filter(lambda n: n != 32))
    | st.just({"shape": [2, 4], "data": np.full(8, np.nan, "<f4").tobytes()})
    | st.just({"shape": [2, 4], "data": np.full(8, np.inf, "<f4").tobytes()})
    | st.just({"shape": [3, 4], "data": bytes(48)}) | st.just({"shape": [2, 5], "data": bytes(40)})
    | st.just({"shape": [2, 4]}) | st.just({"shape": [2, 4], "data": "x" * 32}),
    # the student's value endpoint
    "curriculum": st.sampled_from(["", "a/b", "*", "x" * 65]) | ints | st.none(),
    "update": negative | too_big | st.text(max_size=5) | st.floats() | st.none(),
    "values_tasks": st.just([]) | not_a_list | st.just([[]]) | st.just([[0.5, float("nan")]])
    | st.just([[1.0], [1.0, 2.0]]) | st.lists(st.lists(st.text(max_size=2), min_size=1, max_size=2), min_size=1,
                                               max_size=2),
    "obs": st.just([]) | not_a_list | st.just([None, None]) | st.just([[float("inf")]]) | st.just([["x"]]),
}


OPTIONAL_FIELDS = {"tasks", "exist_ok", "obs", "success", "length"}  # never "added": that could make it valid


def near_valid(valid: dict[str, dict], wrong_key=lambda op, field: field):
    """Strategy of (op, payload): a valid message of ``op`` with one field dropped, added or made wrong.
    Every field of each message in ``valid`` is required, so dropping one makes it invalid too."""
    @st.composite
    def build(draw):
        op = draw(st.sampled_from(sorted(valid)))
        msg = dict(valid[op])
        field = draw(st.sampled_from(sorted(msg)))
        how = draw(st.sampled_from(["drop", "add", "retype"]))
        if how == "drop":
            del msg[field]
        elif how == "add":
            key = draw(st.text(min_size=1, max_size=8).filter(lambda k: k not in msg and k not in OPTIONAL_FIELDS))
            msg[key] = draw(msgpack_values)
        else:
            msg[field] = draw(WRONG[wrong_key(op, field)])
        return op, msgpack.packb(msg, use_bin_type=True)
    return build()


def _packable(value) -> bytes | None:
    try:
        return msgpack.packb(value, use_bin_type=True)
    except (OverflowError, ValueError, TypeError):
        return None


def payloads(ops: tuple[str, ...], valid: dict[str, dict], wrong_key=lambda op, field: field):
    """(op, payload) cases of every kind: random bytes, random msgpack values, near-valid messages."""
    packed = st.builds(_packable, msgpack_values).filter(lambda p: p is not None)
    return st.one_of(st.tuples(st.sampled_from(ops), st.binary(max_size=200)),
                     st.tuples(st.sampled_from(ops), packed),
                     near_valid(valid, wrong_key))


def _single_error(replies: list, what: str, payload: bytes) -> ErrorReply:
    assert len(replies) == 1, f"{len(replies)} replies to a fuzzed {what}"
    assert replies[0].ok is None, f"a fuzzed {what} was accepted: {payload[:80]!r}"
    return ErrorReply.decode(replies[0].err.payload.to_bytes())


def _namespace() -> str:
    return f"fuzz-{uuid.uuid4().hex[:10]}"


# ------------------------------------------------------------------------------------ teacher daemon

TEACHER_OPS = ("sample", "report", "release", "control", "admin")
TEACHER_VALID = {
    "sample": {"v": 1, "client": "fuzzer", "seq": 10**9, "n": 2},
    "report": {"v": 1, "client": "fuzzer", "seq": 10**9,
               "reports": [{"task_id": 10**12, "return": 1.0, "success": None, "length": 3}]},
    "release": {"v": 1, "client": "fuzzer", "task_ids": [10**12]},
    "control": {"v": 1, "op": "describe"},
    "admin": {"v": 1, "op": "create",
              "create": {"teacher": "random", "space": "stump_tracks", "expert_knowledge": "low",
                         "hyperparameters": {}, "seed": 0}},
}
STEP_VALID = {"step": {"v": 1, "client": "fuzzer", "seq": 10**9,
                       "records": [{"task_id": 0, "reward": 1.0, "done": False}]}}
# what a fuzzed request to the curriculum may be told (each changes nothing)
TEACHER_ERRORS = DECODE_ERRORS + (ErrorCode.UNKNOWN_TASK, ErrorCode.CURRICULUM_EXISTS, ErrorCode.INVALID_CONFIG,
                                  ErrorCode.UNKNOWN_TEACHER)


class TeacherWire:
    """A daemon process hosting curriculum ``target`` (20 episodes reported, 2 tasks pending)."""

    def __init__(self, tmp: Path):
        self.keys = Keys()
        self.log_path = tmp / "daemon.log"
        self.daemon = DaemonProcess(free_tcp_port(), tmp / "state", namespace=_namespace(),
                                    extra_args=["--fit-workers", "0"], log_path=self.log_path).start()
        self.client = TeacherClient("target", connect=self.daemon.endpoint, namespace=self.daemon.namespace).open()
        self.client.wait_until_ready(30)
        self.client.create("adr", "stump_tracks", "high", seed=1)
        for _ in range(20):
            task = self.client.sample_task()
            self.client.report_episode(task, 100.0)
        self.client.sample_tasks(2)  # pending: a release that got through would change the state
        self.session = open_session(SessionOptions(connect=[self.daemon.endpoint], namespace=self.daemon.namespace))
        self.step_publisher = self.session.declare_publisher(self.keys.teacher("target", "step"),
                                                             congestion_control=zenoh.CongestionControl.BLOCK)

    def state(self) -> tuple:
        return (self.client.snapshot(), self.client.stats(), self.client.daemon_info(self.daemon_id)["curricula"])

    @property
    def daemon_id(self) -> str:
        return self.client.wait_until_ready(5)[0]

    def send(self, op: str, payload: bytes, curriculum: str = "target") -> ErrorReply:
        replies = list(self.session.get(self.keys.teacher(curriculum, op), payload=payload, timeout=5.0))
        return _single_error(replies, op, payload)

    def log_count(self, text: str) -> int:
        return self.log_path.read_text(errors="replace").count(text)

    def close(self) -> None:
        self.step_publisher.undeclare()
        self.session.close()
        self.client.close(flush=False)
        self.daemon.kill()


@pytest.fixture(scope="module")
def teacher_daemon(tmp_path_factory):
    wire = TeacherWire(tmp_path_factory.mktemp("fuzz-teacher"))
    try:
        yield wire
    finally:
        wire.close()


@pytest.fixture
def teacher(teacher_daemon):
    """The daemon, checked after the test: still up, and nothing changed."""
    before = teacher_daemon.state()
    yield teacher_daemon
    assert teacher_daemon.daemon.process.poll() is None, "the daemon died"
    assert teacher_daemon.state() == before, "fuzzing changed the daemon's state"
    assert teacher_daemon.client.stats()["episodes"] == 20


@pytest.mark.parametrize("examples", EXAMPLES)
@pytest.mark.parametrize("op", TEACHER_OPS)
def test_teacher_queryables_answer_every_fuzzed_request_with_an_error(teacher, op, examples):
    def check(case):
        _, payload = case
        error = teacher.send(op, payload)
        assert error.code in TEACHER_ERRORS and error.message
    assert fuzz(examples, payloads((op,), {op: TEACHER_VALID[op]}), check) == examples


@pytest.mark.parametrize("examples", EXAMPLES)
def test_requests_to_an_absent_curriculum_change_nothing(teacher, examples):
    def check(case):
        op, payload = case
        error = teacher.send(op, payload, curriculum="absent")
        assert error.code in DECODE_ERRORS + (ErrorCode.UNKNOWN_CURRICULUM,)
    assert fuzz(examples, st.tuples(st.sampled_from(TEACHER_OPS), st.binary(max_size=64)), check) == examples


@pytest.mark.parametrize("examples", EXAMPLES)
def test_fuzzed_step_batches_are_each_dropped(teacher, examples):
    dropped = teacher.log_count("dropped a step batch on")
    internal = teacher.log_count("internal error on step batch")
    ran = fuzz(examples, payloads(("step",), STEP_VALID), lambda case: teacher.step_publisher.put(case[1]))
    deadline = time.monotonic() + 30
    while teacher.log_count("dropped a step batch on") < dropped + ran and time.monotonic() < deadline:
        time.sleep(0.05)
    assert teacher.log_count("dropped a step batch on") == dropped + ran  # every one refused, none applied
    assert teacher.log_count("internal error on step batch") == internal


# ------------------------------------------------------------------------------------ env worker

ENV_OPS = ("spec", "reset", "step")
ENV_VALID = {
    "spec": {"v": 1},
    "reset": {"v": 1, "client": "fuzzer", "seq": 0, "seeds": [0, 0], "tasks": [None, None]},
    "step": {"v": 1, "client": "fuzzer", "seq": 1, "actions": {"shape": [2, 4], "data": bytes(32)}},
}
TASK = {"stump_height": 1.5, "obstacle_spacing": 2.0}
ACTIONS = np.linspace(-1, 1, 16, dtype=np.float32).reshape(2, 2, 4)


def _trajectory(env) -> list:
    """reset(seed=3, TASK), then one step, then another: what a learner sees (arrays as bytes)."""
    out = [env.reset(seed=3, options={"task": TASK})[0].tobytes()]
    for actions in ACTIONS:
        obs, rewards, terminated, truncated, _ = env.step(actions)
        out.append((obs.tobytes(), rewards.tobytes(), terminated.tolist(), truncated.tolist()))
    return out


class EnvWire:
    """An env worker process hosting 2 Stump Tracks envs, and the trajectory it gives unfuzzed."""

    def __init__(self, tmp: Path):
        from env_service.launcher import WorkerProcess
        from protocol.remote_env import RemoteVectorEnv

        self.keys = Keys()
        self.worker = WorkerProcess(num_envs=2, namespace=_namespace(), worker_id="fuzz-env",
                                    log_path=tmp / "worker.log").start()
        self.session = open_session(SessionOptions(connect=[self.worker.endpoint], namespace=self.worker.namespace))
        self.open_env = lambda: RemoteVectorEnv("fuzz-env", session=self.session)
        with self.open_env() as env:
            self.spec = env.spec_reply
            self.reference = _trajectory(env)

    def send(self, op: str, payload: bytes) -> ErrorReply:
        replies = list(self.session.get(self.keys.env("fuzz-env", op), payload=payload, timeout=5.0))
        return _single_error(replies, f"env {op}", payload)

    def close(self) -> None:
        self.session.close()
        self.worker.kill()


@pytest.fixture(scope="module")
def env_worker(tmp_path_factory):
    pytest.importorskip("pymunk")
    wire = EnvWire(tmp_path_factory.mktemp("fuzz-env"))
    try:
        yield wire
    finally:
        wire.close()


@pytest.fixture
def env_wire(env_worker):
    """Fuzzed in the middle of an episode: reset and one step before, the next step after, which must
    give exactly the unfuzzed trajectory (no env was stepped, reset or given a task by the fuzz)."""
    with env_worker.open_env() as env:
        actions = iter(ACTIONS)
        seen = [env.reset(seed=3, options={"task": TASK})[0].tobytes()]
        obs, rewards, terminated, truncated, _ = env.step(next(actions))
        seen.append((obs.tobytes(), rewards.tobytes(), terminated.tolist(), truncated.tolist()))
        yield env_worker
        assert env_worker.worker.process.poll() is None, "the env worker died"
        obs, rewards, terminated, truncated, _ = env.step(next(actions))
        seen.append((obs.tobytes(), rewards.tobytes(), terminated.tolist(), truncated.tolist()))
        assert seen == env_worker.reference, "fuzzing changed an env"
    with env_worker.open_env() as env:
        assert env.spec_reply == env_worker.spec and _trajectory(env) == env_worker.reference


def _env_case_is_valid(op: str, payload: bytes) -> bool:
    """The spec request accepts an empty payload or {"v": 1}: not a fuzz case."""
    if op != "spec":
        return False
    try:
        return payload == b"" or msgpack.unpackb(payload) == {"v": 1}
    except Exception:
        return False


@pytest.mark.parametrize("examples", EXAMPLES)
@pytest.mark.parametrize("op", ENV_OPS)
def test_env_worker_answers_every_fuzzed_request_with_an_error(env_wire, op, examples):
    def check(case):
        _, payload = case
        if _env_case_is_valid(op, payload):
            return
        error = env_wire.send(op, payload)
        assert error.code in DECODE_ERRORS and error.message
    assert fuzz(examples, payloads((op,), {op: ENV_VALID[op]}), check) == examples


# ------------------------------------------------------------------------------------ student value endpoint

VALUE_VALID = {"value": {"v": 1, "curriculum": "c", "update": 0, "tasks": [[0.5, 1.0]], "obs": [None]}}
GOOD_VALUE = ValueRequest("c", 3, [[0.5, 1.0], [2.0, -1.0]], [None, [0.1, 0.2, 0.3]])


class ValueWire:
    """A student process serving its value estimator (``value_student.py``)."""

    def __init__(self):
        self.keys = Keys()
        self.namespace, self.endpoint = _namespace(), f"tcp/127.0.0.1:{free_tcp_port()}"
        self.process = subprocess.Popen([sys.executable, str(HERE / "value_student.py"), self.endpoint,
                                         self.namespace, "fuzzed-student"],
                                        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        assert "ready" in self.process.stdout.readline()
        self.session = open_session(SessionOptions(connect=[self.endpoint], namespace=self.namespace))
        self.key = self.keys.student("fuzzed-student", "value")
        deadline = time.monotonic() + 20
        while not list(self.session.get(self.key, payload=GOOD_VALUE.encode(), timeout=5.0)):
            assert time.monotonic() < deadline, "the value endpoint never became reachable"
            time.sleep(0.05)
        self.good = 1

    def ask(self, payload: bytes) -> list:
        return list(self.session.get(self.key, payload=payload, timeout=5.0))

    def good_values(self) -> list[float]:
        replies = self.ask(GOOD_VALUE.encode())
        assert len(replies) == 1 and replies[0].ok is not None
        self.good += 1
        return ValueReply.decode(replies[0].ok.payload.to_bytes()).values

    def calls(self) -> int:
        self.process.stdin.write("calls\n")
        self.process.stdin.flush()
        return int(self.process.stdout.readline())

    def close(self) -> None:
        self.session.close()
        try:
            self.process.stdin.write("exit\n")
            self.process.stdin.close()
            self.process.wait(timeout=20)
        finally:
            if self.process.poll() is None:
                self.process.kill()
            self.process.stdout.close()


@pytest.fixture(scope="module")
def value_student():
    wire = ValueWire()
    try:
        yield wire
    finally:
        wire.close()


@pytest.mark.parametrize("examples", EXAMPLES)
def test_a_students_value_endpoint_answers_every_fuzzed_request_with_an_error(value_student, examples):
    expected = value_student.good_values()
    assert expected == [1.5 - 1, 1.0 + 3]

    def check(case):
        _, payload = case
        error = _single_error(value_student.ask(payload), "value request", payload)
        assert error.code in DECODE_ERRORS and error.message
    ran = fuzz(examples, payloads(("value",), VALUE_VALID,
                                  wrong_key=lambda op, field: "values_tasks" if field == "tasks" else field), check)
    assert ran == examples
    assert value_student.process.poll() is None, "the student died"
    assert value_student.good_values() == expected  # still serving, the same answers
    assert value_student.calls() == value_student.good  # no fuzzed request reached the estimator
