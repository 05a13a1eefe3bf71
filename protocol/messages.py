"""Message types of protocol v1: encoding, and strict validation on decode.

Every message is a msgpack map with ``"v": 1``.  Decoding checks the version first (a mismatch is
``VERSION_MISMATCH``), then that exactly the known fields are present, each with its type and
bounds (anything else is ``BAD_REQUEST``).  No other package builds or parses raw wire dicts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import msgpack

from .errors import BadRequest, ErrorCode, VersionMismatch
from .keys import NAME_RE, PROTOCOL_VERSION

MAX_PAYLOAD_BYTES = 4 * 1024 * 1024
MAX_BATCH = 4096
MAX_DIMS = 32
MAX_SEQ = 2**63 - 1
MAX_HYPERPARAMETERS = 64
MAX_MESSAGE_CHARS = 4096
MAX_OBS = 1024  # values in one observation of a step record or value request
MONITOR_REPORTS = 256  # episode reports one monitor message carries at most
CONTROL_OPS = ("create", "describe", "stats", "delete", "snapshot")

Checker = Callable[[Any, str], Any]


# ----------------------------------------------------------------------------------------- codec

def pack(obj: Mapping[str, Any]) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def unpack(data: bytes) -> dict[str, Any]:
    """Decode a message map and check its version; raises BadRequest / VersionMismatch."""
    if len(data) > MAX_PAYLOAD_BYTES:
        raise BadRequest(f"payload of {len(data)} bytes exceeds the {MAX_PAYLOAD_BYTES}-byte limit")
    try:
        obj = msgpack.unpackb(data, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several unrelated types for bad bytes
        raise BadRequest(f"payload is not valid msgpack: {type(exc).__name__}") from None
    if not isinstance(obj, dict):
        raise BadRequest(f"a message must be a map, got {type(obj).__name__}")
    if "v" not in obj:
        raise BadRequest("missing protocol version field 'v'")
    version = obj["v"]
    if version != PROTOCOL_VERSION or isinstance(version, bool):
        raise VersionMismatch(f"protocol version {version!r} is not supported; this side speaks v{PROTOCOL_VERSION}")
    return obj


# -------------------------------------------------------------------------------------- checkers

def _fields(obj: Mapping[str, Any], what: str, required: Mapping[str, Checker],
            optional: Mapping[str, Checker] | None = None) -> dict[str, Any]:
    optional = optional or {}
    keys = set(obj)
    keys.discard("v")
    missing = [k for k in required if k not in keys]
    if missing:
        raise BadRequest(f"{what}: missing field(s) {missing}")
    unknown = sorted(keys - set(required) - set(optional))
    if unknown:
        raise BadRequest(f"{what}: unknown field(s) {unknown}")
    out = {k: check(obj[k], f"{what}.{k}") for k, check in required.items()}
    for k, check in optional.items():  # an optional field may be absent or nil
        out[k] = check(obj[k], f"{what}.{k}") if obj.get(k) is not None else None
    return out


def _int(low: int = 0, high: int = MAX_SEQ) -> Checker:
    def check(value: Any, path: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise BadRequest(f"{path} must be an integer, got {type(value).__name__}")
        if not low <= value <= high:
            raise BadRequest(f"{path}={value} is outside [{low}, {high}]")
        return value
    return check


def _float(value: Any, path: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise BadRequest(f"{path} must be a number, got {type(value).__name__}")
    value = float(value)
    if not math.isfinite(value):
        raise BadRequest(f"{path} must be finite, got {value}")
    return value


def _bool(value: Any, path: str) -> bool:
    if not isinstance(value, bool):
        raise BadRequest(f"{path} must be a bool, got {type(value).__name__}")
    return value


def _name(value: Any, path: str) -> str:
    if not isinstance(value, str) or not NAME_RE.match(value):
        raise BadRequest(f"{path} must be a name of 1-64 characters from A-Z a-z 0-9 _ . -, got {value!r}")
    return value


def _text(value: Any, path: str) -> str:
    if not isinstance(value, str) or len(value) > MAX_MESSAGE_CHARS:
        raise BadRequest(f"{path} must be a string of at most {MAX_MESSAGE_CHARS} characters")
    return value


def _optional(check: Checker) -> Checker:
    def wrapped(value: Any, path: str) -> Any:
        return None if value is None else check(value, path)
    return wrapped


def _list(check: Checker, low: int = 0, high: int = MAX_BATCH) -> Checker:
    def wrapped(value: Any, path: str) -> list:
        if not isinstance(value, (list, tuple)):
            raise BadRequest(f"{path} must be a list, got {type(value).__name__}")
        if not low <= len(value) <= high:
            raise BadRequest(f"{path} must hold {low} to {high} items, got {len(value)}")
        return [check(v, f"{path}[{i}]") for i, v in enumerate(value)]
    return wrapped


def _map(value: Any, path: str) -> dict:
    if not isinstance(value, dict):
        raise BadRequest(f"{path} must be a map, got {type(value).__name__}")
    return value


def _scalar(value: Any, path: str) -> bool | int | float:
    if isinstance(value, bool):
        return value
    if isinstance(value, int):
        return value
    return _float(value, path)


def _hyperparameters(value: Any, path: str) -> dict[str, Any]:
    value = _map(value, path)
    if len(value) > MAX_HYPERPARAMETERS:
        raise BadRequest(f"{path} holds more than {MAX_HYPERPARAMETERS} entries")
    out = {}
    for k, v in value.items():
        if not isinstance(k, str) or not 0 < len(k) <= 64:
            raise BadRequest(f"{path} keys must be strings of 1-64 characters")
        out[k] = _scalar(v, f"{path}.{k}")
    return out


def _space_dim(value: Any, path: str) -> dict[str, Any]:
    f = _fields(_map(value, path), path, {"name": _text, "low": _float, "high": _float})
    return f


def _space(value: Any, path: str) -> str | dict[str, Any]:
    """A built-in space name, or ``{"dims": [...], "easy"?, "reward_range"?, "name"?}``."""
    if isinstance(value, str):
        return _name(value, path)
    f = _fields(_map(value, path), path, {"dims": _list(_space_dim, 1, MAX_DIMS)},
                {"easy": _list(_float, 1, MAX_DIMS), "reward_range": _list(_float, 2, 2), "name": _name})
    return {k: v for k, v in f.items() if v is not None}


# -------------------------------------------------------------------------------------- messages

@dataclass(frozen=True)
class CreateSpec:
    """What a curriculum is made of (the body of a ``create`` control request)."""

    teacher: str
    space: str | dict[str, Any]
    expert_knowledge: str = "low"
    hyperparameters: dict[str, Any] = field(default_factory=dict)
    seed: int = 0
    scale_reward: bool = False
    rugged_seed: int | None = None

    def to_wire(self) -> dict[str, Any]:
        return {"teacher": self.teacher, "space": self.space, "expert_knowledge": self.expert_knowledge,
                "hyperparameters": dict(self.hyperparameters), "seed": self.seed,
                "scale_reward": self.scale_reward, "rugged_seed": self.rugged_seed}

    @classmethod
    def from_wire(cls, value: Any, path: str = "create") -> "CreateSpec":
        f = _fields(_map(value, path), path,
                    {"teacher": _name, "space": _space},
                    {"expert_knowledge": _name, "hyperparameters": _hyperparameters, "seed": _int(0, 2**32 - 1),
                     "scale_reward": _bool, "rugged_seed": _int(0, 2**32 - 1)})
        return cls(teacher=f["teacher"], space=f["space"],
                   expert_knowledge=f["expert_knowledge"] or "low",
                   hyperparameters=f["hyperparameters"] or {},
                   seed=f["seed"] or 0, scale_reward=bool(f["scale_reward"]), rugged_seed=f["rugged_seed"])


@dataclass(frozen=True)
class ControlRequest:
    op: str
    create: CreateSpec | None = None
    exist_ok: bool = False

    def encode(self) -> bytes:
        msg: dict[str, Any] = {"v": PROTOCOL_VERSION, "op": self.op}
        if self.create is not None:
            msg["create"] = self.create.to_wire()
            msg["exist_ok"] = self.exist_ok
        return pack(msg)

    @classmethod
    def decode(cls, data: bytes) -> "ControlRequest":
        obj = unpack(data)
        op = obj.get("op")
        if op not in CONTROL_OPS:
            raise BadRequest(f"control.op must be one of {list(CONTROL_OPS)}, got {op!r}")
        if op == "create":
            f = _fields(obj, "control", {"op": _text, "create": CreateSpec.from_wire}, {"exist_ok": _bool})
            return cls(op, f["create"], bool(f["exist_ok"]))
        _fields(obj, "control", {"op": _text})
        return cls(op)


# The hot messages (sample, report and their replies) first try a fast path that accepts only a
# well-formed message; anything else falls through to the generic checks, which name the problem.

def _is_name(value: Any) -> bool:
    return type(value) is str and NAME_RE.match(value) is not None


def _is_count(value: Any, low: int, high: int) -> bool:
    return type(value) is int and low <= value <= high


def _is_finite(value: Any) -> bool:
    return (type(value) is float and math.isfinite(value)) or type(value) is int


@dataclass(frozen=True)
class SampleRequest:
    client: str
    seq: int
    n: int = 1

    def encode(self) -> bytes:
        return pack({"v": PROTOCOL_VERSION, "client": self.client, "seq": self.seq, "n": self.n})

    @classmethod
    def decode(cls, data: bytes) -> "SampleRequest":
        obj = unpack(data)
        if (len(obj) == 4 and _is_name(obj.get("client")) and _is_count(obj.get("seq"), 0, MAX_SEQ)
                and _is_count(obj.get("n"), 1, MAX_BATCH)):
            return cls(obj["client"], obj["seq"], obj["n"])
        f = _fields(obj, "sample", {"client": _name, "seq": _int(), "n": _int(1, MAX_BATCH)})
        return cls(f["client"], f["seq"], f["n"])


@dataclass(frozen=True)
class WireTask:
    task_id: int
    params: list[float]


def _wire_task(value: Any, path: str) -> WireTask:
    f = _fields(_map(value, path), path, {"task_id": _int(), "params": _list(_float, 1, MAX_DIMS)})
    return WireTask(f["task_id"], f["params"])


@dataclass(frozen=True)
class SampleReply:
    tasks: list[WireTask]

    def encode(self) -> bytes:
        return pack({"v": PROTOCOL_VERSION,
                     "tasks": [{"task_id": t.task_id, "params": t.params} for t in self.tasks]})

    @classmethod
    def decode(cls, data: bytes) -> "SampleReply":
        obj = unpack(data)
        tasks = obj.get("tasks")
        if len(obj) == 2 and type(tasks) is list and 1 <= len(tasks) <= MAX_BATCH:
            fast = [WireTask(t["task_id"], t["params"]) for t in tasks if _is_wire_task(t)]
            if len(fast) == len(tasks):
                return cls(fast)
        f = _fields(obj, "sample_reply", {"tasks": _list(_wire_task, 1, MAX_BATCH)})
        return cls(f["tasks"])


def _is_wire_task(t: Any) -> bool:
    if type(t) is not dict or len(t) != 2 or not _is_count(t.get("task_id"), 0, MAX_SEQ):
        return False
    params = t.get("params")
    return type(params) is list and 1 <= len(params) <= MAX_DIMS and all(_is_finite(v) for v in params)


@dataclass(frozen=True)
class EpisodeReport:
    task_id: int
    episodic_return: float
    success: bool | None = None
    length: int | None = None

    def to_wire(self) -> dict[str, Any]:
        return {"task_id": self.task_id, "return": self.episodic_return, "success": self.success,
                "length": self.length}


def _episode_report(value: Any, path: str) -> EpisodeReport:
    f = _fields(_map(value, path), path, {"task_id": _int(), "return": _float},
                {"success": _optional(_bool), "length": _optional(_int(0, 2**31 - 1))})
    return EpisodeReport(f["task_id"], f["return"], f["success"], f["length"])


def _fast_report(r: Any) -> EpisodeReport | None:
    """The report if ``r`` is a well-formed report map, else None (the generic check explains why)."""
    if type(r) is not dict or not 2 <= len(r) <= 4:
        return None
    task_id, ret = r.get("task_id"), r.get("return")
    success, length = r.get("success"), r.get("length")
    if (not _is_count(task_id, 0, MAX_SEQ) or not _is_finite(ret)
            or not (success is None or type(success) is bool)
            or not (length is None or _is_count(length, 0, 2**31 - 1))
            or len(r) != 2 + ("success" in r) + ("length" in r)):
        return None
    return EpisodeReport(task_id, float(ret), success, length)


@dataclass(frozen=True)
class ReportRequest:
    client: str
    seq: int
    reports: list[EpisodeReport]

    def encode(self) -> bytes:
        return pack({"v": PROTOCOL_VERSION, "client": self.client, "seq": self.seq,
                     "reports": [r.to_wire() for r in self.reports]})

    @classmethod
    def decode(cls, data: bytes) -> "ReportRequest":
        obj = unpack(data)
        reports = obj.get("reports")
        if (len(obj) == 4 and _is_name(obj.get("client")) and _is_count(obj.get("seq"), 0, MAX_SEQ)
                and type(reports) is list and 1 <= len(reports) <= MAX_BATCH):
            fast = [_fast_report(r) for r in reports]
            if None not in fast and len({r.task_id for r in fast}) == len(fast):
                return cls(obj["client"], obj["seq"], fast)
        f = _fields(obj, "report", {"client": _name, "seq": _int(), "reports": _list(_episode_report, 1, MAX_BATCH)})
        ids = [r.task_id for r in f["reports"]]
        if len(set(ids)) != len(ids):
            raise BadRequest("report: a batch names the same task_id twice")
        return cls(f["client"], f["seq"], f["reports"])


@dataclass(frozen=True)
class ReportReply:
    acked: int
    applied: int
    duplicate: bool

    def encode(self) -> bytes:
        return pack({"v": PROTOCOL_VERSION, "acked": self.acked, "applied": self.applied,
                     "duplicate": self.duplicate})

    @classmethod
    def decode(cls, data: bytes) -> "ReportReply":
        obj = unpack(data)
        if (len(obj) == 4 and _is_count(obj.get("acked"), 0, MAX_SEQ) and _is_count(obj.get("applied"), 0, MAX_BATCH)
                and type(obj.get("duplicate")) is bool):
            return cls(obj["acked"], obj["applied"], obj["duplicate"])
        f = _fields(obj, "report_reply", {"acked": _int(), "applied": _int(0, MAX_BATCH),
                                                   "duplicate": _bool})
        return cls(f["acked"], f["applied"], f["duplicate"])


@dataclass(frozen=True)
class ReleaseRequest:
    """Tasks ``client`` sampled and will never report (an episode cut short: an early reset, the end
    of training, a closed env).  Releasing is idempotent: a task no longer pending (already reported,
    released or expired) is skipped, so a re-sent request changes nothing."""

    client: str
    task_ids: list[int]

    def encode(self) -> bytes:
        return pack({"v": PROTOCOL_VERSION, "client": self.client, "task_ids": list(self.task_ids)})

    @classmethod
    def decode(cls, data: bytes) -> "ReleaseRequest":
        f = _fields(unpack(data), "release", {"client": _name, "task_ids": _list(_int(), 1, MAX_BATCH)})
        if len(set(f["task_ids"])) != len(f["task_ids"]):
            raise BadRequest("release: the same task_id is named twice")
        return cls(f["client"], f["task_ids"])


@dataclass(frozen=True)
class ReleaseReply:
    """``released``: how many of the named tasks were pending and are released now."""

    released: int

    def encode(self) -> bytes:
        return pack({"v": PROTOCOL_VERSION, "released": self.released})

    @classmethod
    def decode(cls, data: bytes) -> "ReleaseReply":
        f = _fields(unpack(data), "release_reply", {"released": _int(0, MAX_BATCH)})
        return cls(f["released"])


@dataclass(frozen=True)
class StepRecord:
    """One student step.  ``obs`` is optional: the observation the step's action was taken in (so
    the first record of an episode carries its initial state, which SPDL asks value estimates for)."""

    task_id: int
    reward: float
    done: bool
    obs: list[float] | None = None

    def to_wire(self) -> dict[str, Any]:
        return {"task_id": self.task_id, "reward": self.reward, "done": self.done, "obs": self.obs}


def _step_record(value: Any, path: str) -> StepRecord:
    f = _fields(_map(value, path), path, {"task_id": _int(), "reward": _float, "done": _bool},
                {"obs": _optional(_list(_float, 0, MAX_OBS))})
    return StepRecord(f["task_id"], f["reward"], f["done"], f["obs"])


@dataclass(frozen=True)
class StepBatch:
    """Per-step records, published (not acknowledged) on a curriculum's ``step`` key."""

    client: str
    seq: int
    records: list[StepRecord]

    def encode(self) -> bytes:
        return pack({"v": PROTOCOL_VERSION, "client": self.client, "seq": self.seq,
                     "records": [r.to_wire() for r in self.records]})

    @classmethod
    def decode(cls, data: bytes) -> "StepBatch":
        f = _fields(unpack(data), "step", {"client": _name, "seq": _int(),
                                           "records": _list(_step_record, 1, MAX_BATCH)})
        return cls(f["client"], f["seq"], f["records"])


@dataclass(frozen=True)
class ValueRequest:
    """The daemon asks a student for value estimates (``<root>/v1/student/<client>/value``).

    ``tasks`` are the env parameters of finished episodes of ``curriculum``, ``obs`` their initial
    observations where known (one entry per task, each a list or nil); ``update`` names the
    teacher's request.  The answer is a :class:`ValueReply` with one value per task, in order.
    """

    curriculum: str
    update: int
    tasks: list[list[float]]
    obs: list[list[float] | None]

    def encode(self) -> bytes:
        return pack({"v": PROTOCOL_VERSION, "curriculum": self.curriculum, "update": self.update,
                     "tasks": self.tasks, "obs": self.obs})

    @classmethod
    def decode(cls, data: bytes) -> "ValueRequest":
        f = _fields(unpack(data), "value", {"curriculum": _name, "update": _int(),
                                            "tasks": _list(_list(_float, 1, MAX_DIMS), 1, MAX_BATCH),
                                            "obs": _list(_optional(_list(_float, 0, MAX_OBS)), 1, MAX_BATCH)})
        if len({len(t) for t in f["tasks"]}) != 1:
            raise BadRequest("value.tasks must all have the same number of values")
        if len(f["obs"]) != len(f["tasks"]):
            raise BadRequest(f"value.obs must hold one entry per task ({len(f['tasks'])}), got {len(f['obs'])}")
        return cls(f["curriculum"], f["update"], f["tasks"], f["obs"])


@dataclass(frozen=True)
class ValueReply:
    values: list[float]

    def encode(self) -> bytes:
        return pack({"v": PROTOCOL_VERSION, "values": self.values})

    @classmethod
    def decode(cls, data: bytes) -> "ValueReply":
        f = _fields(unpack(data), "value_reply", {"values": _list(_float, 1, MAX_BATCH)})
        return cls(f["values"])


@dataclass(frozen=True)
class MonitorReport:
    """One applied episode report as a monitor message carries it: ``episode`` is the curriculum's
    episode count once it was applied (1 for the first), ``params`` the task's env parameters."""

    episode: int
    params: list[float]
    episodic_return: float
    success: bool

    def to_wire(self) -> dict[str, Any]:
        return {"episode": self.episode, "params": self.params, "return": self.episodic_return,
                "success": self.success}


def _monitor_report(value: Any, path: str) -> MonitorReport:
    f = _fields(_map(value, path), path, {"episode": _int(), "params": _list(_float, 1, MAX_DIMS),
                                          "return": _float, "success": _bool})
    return MonitorReport(f["episode"], f["params"], f["return"], f["success"])


@dataclass(frozen=True)
class MonitorMessage:
    """What a daemon publishes on ``<root>/v1/teacher/<cur>/monitor`` every monitor interval.

    ``stats`` is the curriculum's ``stats`` (as the control op returns it), ``teacher`` its teacher's
    ``describe()`` and ``samples`` non-exploratory tasks (env parameters) drawn without touching the
    teacher's state.  Added later, compatibly (None or empty from a daemon that predates them):
    ``daemon`` (the publishing daemon's id), ``interval`` (seconds between messages), ``reports``
    (the episodes applied since the previous message, the latest :data:`MONITOR_REPORTS` of them) and
    ``clients_active`` (clients that sampled or reported in the last ``max(10, 2 x interval)`` s).
    Being a publication read by tools of other versions, decoding ignores fields it does not know.
    """

    curriculum: str
    time: float
    stats: dict[str, Any]
    teacher: dict[str, Any]
    samples: list[list[float]]
    daemon: str | None = None
    interval: float | None = None
    reports: list[MonitorReport] = field(default_factory=list)
    clients_active: int | None = None

    def encode(self) -> bytes:
        return pack({"v": PROTOCOL_VERSION, "curriculum": self.curriculum, "time": self.time, "stats": self.stats,
                     "teacher": self.teacher, "samples": self.samples, "daemon": self.daemon,
                     "interval": self.interval, "reports": [r.to_wire() for r in self.reports],
                     "clients_active": self.clients_active})

    @classmethod
    def decode(cls, data: bytes) -> "MonitorMessage":
        obj = unpack(data)
        known = {"curriculum", "time", "stats", "teacher", "samples", "daemon", "interval", "reports",
                 "clients_active"}
        f = _fields({k: v for k, v in obj.items() if k in known}, "monitor",
                    {"curriculum": _name, "time": _float, "stats": _map, "teacher": _map,
                     "samples": _list(_list(_float, 1, MAX_DIMS))},
                    {"daemon": _name, "interval": _float, "reports": _list(_monitor_report),
                     "clients_active": _int(0, MAX_SEQ)})
        return cls(f["curriculum"], f["time"], f["stats"], f["teacher"], f["samples"], f["daemon"], f["interval"],
                   f["reports"] or [], f["clients_active"])


@dataclass(frozen=True)
class ErrorReply:
    code: ErrorCode
    message: str

    def encode(self) -> bytes:
        return pack({"v": PROTOCOL_VERSION, "code": self.code.value, "message": self.message[:MAX_MESSAGE_CHARS]})

    @classmethod
    def decode(cls, data: bytes) -> "ErrorReply":
        f = _fields(unpack(data), "error", {"code": _text, "message": _text})
        try:
            code = ErrorCode(f["code"])
        except ValueError:
            raise BadRequest(f"error.code {f['code']!r} is not a protocol v1 error code") from None
        return cls(code, f["message"])


def encode_reply(body: Mapping[str, Any]) -> bytes:
    """A success reply for control and info requests: a free-form map with the version added."""
    return pack({"v": PROTOCOL_VERSION, **body})


def decode_reply(data: bytes, what: str, required: Sequence[str]) -> dict[str, Any]:
    """A control/info reply: check the version and that ``required`` fields are present."""
    obj = unpack(data)
    missing = [k for k in required if k not in obj]
    if missing:
        raise BadRequest(f"{what} reply is missing field(s) {missing}")
    return obj


def decode_info_request(data: bytes) -> None:
    """The daemon info request carries only the version (an empty payload is accepted too)."""
    if data:
        _fields(unpack(data), "info", {})


def encode_info_request() -> bytes:
    return pack({"v": PROTOCOL_VERSION})
