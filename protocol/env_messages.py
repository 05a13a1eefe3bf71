"""Env-worker messages of protocol v1: spec, reset and batched step, with strict validation.

An env worker hosts ``num_envs`` copies of one environment under ``<root>/v1/env/<worker_id>/{spec,
reset,step}``.  Every message is a msgpack map with ``"v": 1`` and is decoded with the same strict
helpers as the teacher messages (:mod:`protocol.messages`): exactly the known fields, each with its
type and bounds, else ``BAD_REQUEST``.

Wire format of arrays.  Observations, actions and rewards travel as raw little-endian bytes in a
map ``{"shape": [n, d], "data": <bytes>}``: float32 for observations and actions (the spaces'
dtype), float64 for rewards (what a gymnasium env returns, so remote rewards are bitwise the local
ones).  Measured on 8 x 24 observations: 7 us to pack, unpack and rebuild the array from bytes
against 58 us from nested lists, and 776 against 1758 bytes.  Flags (terminated, truncated) are
lists of bools; per-env infos are small maps (numbers, bools, strings and one level of nested maps,
e.g. the task).

Requests that change env state (reset, step) carry ``client`` and ``seq``.  A worker remembers the
last reply per client: a request re-sent with the same (client, seq) after a lost reply gets that
reply again and steps nothing twice, so clients may retry.

Step semantics (see :class:`EnvSpec`): autoreset is gymnasium's NEXT_STEP mode.  When env i ends
(terminated or truncated) at step t, the step-t reply holds its final observation and info; at step
t + 1 the action for env i is ignored, env i is reset (with ``tasks[i]`` of that request when given,
else its current task; no new seed) and the reply holds the reset observation and info, reward 0,
terminated and truncated False.  Actions must be finite (NaN or inf: ``BAD_REQUEST``, nothing is
stepped); finite values outside the action bounds are clipped to them by the worker, which changes
nothing for Stump Tracks (its motors saturate at |a| = 1 and the torque cost uses min(|a|, 1)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from .errors import BadRequest
from .keys import PROTOCOL_VERSION
from .messages import (MAX_BATCH, MAX_DIMS, _bool, _fields, _float, _int, _list, _map, _name,
                       _optional, _text, pack, unpack)

AUTORESET_MODE = "next_step"
ACTION_BOUNDS = "clip"
MAX_OBS_DIM = 4096
MAX_INFO_KEYS = 32
MAX_SEED = 2**63 - 1
OBS_DTYPE = np.dtype("<f4")
ACTION_DTYPE = np.dtype("<f4")
REWARD_DTYPE = np.dtype("<f8")
_DTYPE_NAMES = {"float32": OBS_DTYPE, "float64": REWARD_DTYPE}


# ----------------------------------------------------------------------------------- checkers

def _bound(value: Any, path: str) -> float:
    """A space bound: a number, infinite allowed, NaN not."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise BadRequest(f"{path} must be a number, got {type(value).__name__}")
    value = float(value)
    if math.isnan(value):
        raise BadRequest(f"{path} must not be NaN")
    return value


def _key(value: Any, path: str) -> str:
    if not isinstance(value, str) or not 0 < len(value) <= 64:
        raise BadRequest(f"{path}: keys must be strings of 1-64 characters, got {value!r}")
    return value


def _task(value: Any, path: str) -> dict[str, float]:
    """Named task parameters; which names an env accepts is the worker's check."""
    value = _map(value, path)
    if not 0 < len(value) <= MAX_DIMS:
        raise BadRequest(f"{path} must hold 1 to {MAX_DIMS} parameters, got {len(value)}")
    return {_key(k, path): _float(v, f"{path}.{k}") for k, v in value.items()}


_SCALARS = (bool, int, float, type(None))  # floats may be inf or NaN: an info reports, it does not command


def _info_map(value: Any, path: str, nested: bool) -> dict[str, Any]:
    # Checked on every step reply, so the common case (plain scalars) stays on a short path.
    value = _map(value, path)
    if len(value) > MAX_INFO_KEYS:
        raise BadRequest(f"{path} holds more than {MAX_INFO_KEYS} entries")
    for k, v in value.items():
        if not isinstance(k, str) or not 0 < len(k) <= 64:
            raise BadRequest(f"{path}: keys must be strings of 1-64 characters, got {k!r}")
        if isinstance(v, _SCALARS):
            continue
        if isinstance(v, str):
            _text(v, f"{path}.{k}")
        elif nested and isinstance(v, dict):
            _info_map(v, f"{path}.{k}", nested=False)
        else:
            raise BadRequest(f"{path}.{k} must be a number, bool, string, nil or a flat map, "
                             f"got {type(v).__name__}")
    return value


def _info(value: Any, path: str) -> dict[str, Any]:
    return _info_map(value, path, nested=True)


def _array_checker(dtype: np.dtype, ndim: int) -> Any:
    """``{"shape": [...], "data": bytes}`` -> a writable numpy array of ``dtype``."""
    def check(value: Any, path: str) -> np.ndarray:
        f = _fields(_map(value, path), path, {"shape": _list(_int(0, max(MAX_BATCH, MAX_OBS_DIM)), ndim, ndim),
                                              "data": _bytes})
        shape = tuple(f["shape"])
        expected = math.prod(shape) * dtype.itemsize
        if len(f["data"]) != expected:
            raise BadRequest(f"{path}: {len(f['data'])} bytes do not hold shape {list(shape)} of {dtype.name} "
                             f"({expected} bytes)")
        return np.frombuffer(f["data"], dtype=dtype).reshape(shape).copy()
    return check


def _bytes(value: Any, path: str) -> bytes:
    if not isinstance(value, (bytes, bytearray)):
        raise BadRequest(f"{path} must be binary, got {type(value).__name__}")
    return bytes(value)


def _array_wire(array: np.ndarray, dtype: np.dtype) -> dict[str, Any]:
    array = np.ascontiguousarray(array, dtype=dtype)
    return {"shape": list(array.shape), "data": array.tobytes()}


_obs_batch = _array_checker(OBS_DTYPE, 2)
_action_batch = _array_checker(ACTION_DTYPE, 2)
_reward_batch = _array_checker(REWARD_DTYPE, 1)


def _dtype_name(value: Any, path: str) -> str:
    if value not in _DTYPE_NAMES:
        raise BadRequest(f"{path} must be one of {sorted(_DTYPE_NAMES)}, got {value!r}")
    return value


def _count(n: int, items: Sequence[Any] | np.ndarray, what: str) -> None:
    if len(items) != n:
        raise BadRequest(f"{what} holds {len(items)} entries for {n} envs")


# ----------------------------------------------------------------------------------- spec

@dataclass(frozen=True)
class BoxSpec:
    """A box space: shape, per-element bounds (inf allowed) and dtype name."""

    shape: tuple[int, ...]
    low: list[float]
    high: list[float]
    dtype: str = "float32"

    def to_wire(self) -> dict[str, Any]:
        return {"shape": list(self.shape), "low": list(self.low), "high": list(self.high), "dtype": self.dtype}

    @classmethod
    def from_wire(cls, value: Any, path: str = "space") -> "BoxSpec":
        f = _fields(_map(value, path), path, {"shape": _list(_int(1, MAX_OBS_DIM), 1, 4),
                                              "low": _list(_bound, 1, MAX_OBS_DIM),
                                              "high": _list(_bound, 1, MAX_OBS_DIM), "dtype": _dtype_name})
        size = math.prod(f["shape"])
        if len(f["low"]) != size or len(f["high"]) != size:
            raise BadRequest(f"{path}: low/high must hold {size} values for shape {f['shape']}")
        if any(lo > hi for lo, hi in zip(f["low"], f["high"])):
            raise BadRequest(f"{path}: a low bound exceeds its high bound")
        return cls(tuple(f["shape"]), f["low"], f["high"], f["dtype"])


@dataclass(frozen=True)
class EnvSpecRequest:
    """Asks a worker what it serves; carries only the version (an empty payload is accepted too)."""

    def encode(self) -> bytes:
        return pack({"v": PROTOCOL_VERSION})

    @classmethod
    def decode(cls, data: bytes) -> "EnvSpecRequest":
        if data:
            _fields(unpack(data), "env_spec", {})
        return cls()


@dataclass(frozen=True)
class EnvSpec:
    """What a worker serves: the reply to a spec request."""

    worker_id: str
    env: str
    body: str
    num_envs: int
    observation: BoxSpec
    action: BoxSpec
    max_episode_steps: int
    task_names: list[str]
    autoreset_mode: str = AUTORESET_MODE
    action_bounds: str = ACTION_BOUNDS

    def encode(self) -> bytes:
        return pack({"v": PROTOCOL_VERSION, "worker_id": self.worker_id, "env": self.env, "body": self.body,
                     "num_envs": self.num_envs, "observation": self.observation.to_wire(),
                     "action": self.action.to_wire(), "max_episode_steps": self.max_episode_steps,
                     "task_names": list(self.task_names), "autoreset_mode": self.autoreset_mode,
                     "action_bounds": self.action_bounds})

    @classmethod
    def decode(cls, data: bytes) -> "EnvSpec":
        f = _fields(unpack(data), "env_spec_reply", {
            "worker_id": _name, "env": _name, "body": _name, "num_envs": _int(1, MAX_BATCH),
            "observation": BoxSpec.from_wire, "action": BoxSpec.from_wire,
            "max_episode_steps": _int(1, 2**31 - 1), "task_names": _list(_key, 0, MAX_DIMS),
            "autoreset_mode": _text, "action_bounds": _text})
        if f["autoreset_mode"] != AUTORESET_MODE:
            raise BadRequest(f"env_spec_reply.autoreset_mode {f['autoreset_mode']!r} is not {AUTORESET_MODE!r}")
        if f["action_bounds"] != ACTION_BOUNDS:
            raise BadRequest(f"env_spec_reply.action_bounds {f['action_bounds']!r} is not {ACTION_BOUNDS!r}")
        return cls(**f)


# ----------------------------------------------------------------------------------- reset

@dataclass(frozen=True)
class EnvResetRequest:
    """Reset every env: per-env seed (None: keep the env's RNG) and task (None: keep its task)."""

    client: str
    seq: int
    seeds: list[int | None]
    tasks: list[dict[str, float] | None]

    def encode(self) -> bytes:
        return pack({"v": PROTOCOL_VERSION, "client": self.client, "seq": self.seq,
                     "seeds": list(self.seeds), "tasks": list(self.tasks)})

    @classmethod
    def decode(cls, data: bytes) -> "EnvResetRequest":
        f = _fields(unpack(data), "env_reset", {
            "client": _name, "seq": _int(), "seeds": _list(_optional(_int(0, MAX_SEED)), 1, MAX_BATCH),
            "tasks": _list(_optional(_task), 1, MAX_BATCH)})
        _count(len(f["seeds"]), f["tasks"], "env_reset.tasks")
        return cls(f["client"], f["seq"], f["seeds"], f["tasks"])


@dataclass(frozen=True)
class EnvResetReply:
    obs: np.ndarray  # (num_envs, obs_dim) float32
    infos: list[dict[str, Any]]

    def encode(self) -> bytes:
        return pack({"v": PROTOCOL_VERSION, "obs": _array_wire(self.obs, OBS_DTYPE), "infos": self.infos})

    @classmethod
    def decode(cls, data: bytes) -> "EnvResetReply":
        f = _fields(unpack(data), "env_reset_reply", {"obs": _obs_batch, "infos": _list(_info, 1, MAX_BATCH)})
        _count(len(f["obs"]), f["infos"], "env_reset_reply.infos")
        return cls(f["obs"], f["infos"])


# ----------------------------------------------------------------------------------- step

@dataclass(frozen=True)
class EnvStepRequest:
    """One step of every env; ``tasks[i]`` (optional) is used if env i autoresets in this step."""

    client: str
    seq: int
    actions: np.ndarray  # (num_envs, action_dim) float32, finite
    tasks: list[dict[str, float] | None] | None = None

    def encode(self) -> bytes:
        msg: dict[str, Any] = {"v": PROTOCOL_VERSION, "client": self.client, "seq": self.seq,
                               "actions": _array_wire(self.actions, ACTION_DTYPE)}
        if self.tasks is not None:
            msg["tasks"] = list(self.tasks)
        return pack(msg)

    @classmethod
    def decode(cls, data: bytes) -> "EnvStepRequest":
        f = _fields(unpack(data), "env_step", {"client": _name, "seq": _int(), "actions": _action_batch},
                    {"tasks": _list(_optional(_task), 1, MAX_BATCH)})
        actions = f["actions"]
        if not np.isfinite(actions).all():
            raise BadRequest("env_step.actions contains NaN or inf")
        if f["tasks"] is not None:
            _count(len(actions), f["tasks"], "env_step.tasks")
        return cls(f["client"], f["seq"], actions, f["tasks"])


@dataclass(frozen=True)
class EnvStepReply:
    obs: np.ndarray  # (num_envs, obs_dim) float32
    rewards: np.ndarray  # (num_envs,) float64
    terminated: list[bool]
    truncated: list[bool]
    infos: list[dict[str, Any]] = field(default_factory=list)

    def encode(self) -> bytes:
        return pack({"v": PROTOCOL_VERSION, "obs": _array_wire(self.obs, OBS_DTYPE),
                     "rewards": _array_wire(self.rewards, REWARD_DTYPE),
                     "terminated": [bool(x) for x in self.terminated],
                     "truncated": [bool(x) for x in self.truncated], "infos": self.infos})

    @classmethod
    def decode(cls, data: bytes) -> "EnvStepReply":
        f = _fields(unpack(data), "env_step_reply", {
            "obs": _obs_batch, "rewards": _reward_batch, "terminated": _list(_bool, 1, MAX_BATCH),
            "truncated": _list(_bool, 1, MAX_BATCH), "infos": _list(_info, 1, MAX_BATCH)})
        n = len(f["obs"])
        for name in ("rewards", "terminated", "truncated", "infos"):
            _count(n, f[name], f"env_step_reply.{name}")
        return cls(f["obs"], f["rewards"], f["terminated"], f["truncated"], f["infos"])


def task_to_wire(task: Mapping[str, Any] | None) -> dict[str, float] | None:
    """A task mapping as the wire carries it (floats), or None."""
    if task is None:
        return None
    if not isinstance(task, Mapping):
        raise BadRequest(f"a task must be a mapping of parameter names to numbers, got {type(task).__name__}")
    return _task({str(k): (float(v) if isinstance(v, (np.floating, np.integer)) else v) for k, v in task.items()},
                 "task")


__all__ = ["AUTORESET_MODE", "ACTION_BOUNDS", "BoxSpec", "EnvSpecRequest", "EnvSpec", "EnvResetRequest",
           "EnvResetReply", "EnvStepRequest", "EnvStepReply", "task_to_wire"]
