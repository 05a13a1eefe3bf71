"""Env-worker messages of protocol v1: spec, reset and batched step, with strict validation.

An env worker hosts ``num_envs`` copies of one environment under ``<root>/v1/env/<worker_id>/{spec,
reset,step}``.  Every message is a msgpack map with ``"v": 1``, declared and decoded with the codec
of :mod:`protocol.messages`: exactly the known fields, each with its type and bounds, else
``BAD_REQUEST``.  The public message classes hold numpy arrays; each has a private wire struct
that is what goes on the wire.

Wire format of arrays.  Observations, actions and rewards travel as raw little-endian bytes in a
map ``{"shape": [n, d], "data": <bytes>}``: float32 for observations and actions (the spaces'
dtype), float64 for rewards (what a gymnasium env returns, so remote rewards are bitwise the local
ones).  Decoded arrays are writable copies.  Flags (terminated, truncated) are lists of bools;
per-env infos are small maps (numbers, bools, strings and one level of nested maps, e.g. the task).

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
from typing import Any, Literal, Mapping, Sequence, Union

import msgspec
import numpy as np

from .errors import BadRequest
from .codec import MAX_BATCH, Message, convert_as, decode_as, int_in, list_of, map_of
from .messages import MAX_DIMS, Finite, Key, Name, Seq, Text

AUTORESET_MODE = "next_step"
ACTION_BOUNDS = "clip"
MAX_OBS_DIM = 4096
MAX_INFO_KEYS = 32
MAX_SEED = 2**63 - 1
OBS_DTYPE = np.dtype("<f4")
ACTION_DTYPE = np.dtype("<f4")
REWARD_DTYPE = np.dtype("<f8")


# ----------------------------------------------------------------------------------- field types

Task = map_of(Key, Finite, 1, MAX_DIMS, noun="parameters")  # named task parameters; the worker checks the names
_Scalar = Union[bool, int, float, None, Text]  # floats may be inf or NaN: an info reports, it does not command
Info = map_of(Key, Union[bool, int, float, None, Text, map_of(Key, _Scalar, 0, MAX_INFO_KEYS)], 0, MAX_INFO_KEYS)
_Dim = int_in(0, max(MAX_BATCH, MAX_OBS_DIM))
Flags = list_of(bool, 1, MAX_BATCH)


class _Array2(msgspec.Struct, forbid_unknown_fields=True):
    shape: list_of(_Dim, 2, 2)
    data: bytearray


class _Array1(msgspec.Struct, forbid_unknown_fields=True):
    shape: list_of(_Dim, 1, 1)
    data: bytearray


def _to_wire(array: np.ndarray, dtype: np.dtype, wire: type) -> Any:
    array = np.ascontiguousarray(array, dtype=dtype)
    return wire(list(array.shape), array.tobytes())


def _from_wire(wire: _Array1 | _Array2, dtype: np.dtype, path: str) -> np.ndarray:
    """The writable array ``wire`` holds (its bytes are a fresh bytearray: no further copy)."""
    expected = math.prod(wire.shape) * dtype.itemsize
    if len(wire.data) != expected:
        raise BadRequest(f"{path}: {len(wire.data)} bytes do not hold shape {wire.shape} of {dtype.name} "
                         f"({expected} bytes)")
    return np.frombuffer(wire.data, dtype=dtype).reshape(wire.shape)


def _count(n: int, items: Sequence[Any] | np.ndarray, what: str) -> None:
    if len(items) != n:
        raise BadRequest(f"{what} holds {len(items)} entries for {n} envs")


# ----------------------------------------------------------------------------------- spec

class _BoxWire(msgspec.Struct, forbid_unknown_fields=True):
    shape: list_of(int_in(1, MAX_OBS_DIM), 1, 4)
    low: list_of(float, 1, MAX_OBS_DIM)  # infinite allowed, NaN not (checked by BoxSpec)
    high: list_of(float, 1, MAX_OBS_DIM)
    dtype: Literal["float32", "float64"]


@dataclass(frozen=True)
class BoxSpec:
    """A box space: shape, per-element bounds (inf allowed) and dtype name."""

    shape: tuple[int, ...]
    low: list[float]
    high: list[float]
    dtype: str = "float32"

    def to_wire(self) -> dict[str, Any]:
        return {"shape": list(self.shape), "low": list(self.low), "high": list(self.high), "dtype": self.dtype}

    def _wire(self) -> _BoxWire:
        return _BoxWire(list(self.shape), list(self.low), list(self.high), self.dtype)  # type: ignore[arg-type]

    @classmethod
    def from_wire(cls, value: Any, path: str = "space") -> "BoxSpec":
        return cls._from(convert_as(value, _BoxWire, path), path)

    @classmethod
    def _from(cls, w: _BoxWire, path: str) -> "BoxSpec":
        for name, bounds in (("low", w.low), ("high", w.high)):
            nan = next((i for i, x in enumerate(bounds) if math.isnan(x)), None)
            if nan is not None:
                raise BadRequest(f"{path}.{name}[{nan}] must not be NaN")
        size = math.prod(w.shape)
        if len(w.low) != size or len(w.high) != size:
            raise BadRequest(f"{path}: low/high must hold {size} values for shape {w.shape}")
        if any(lo > hi for lo, hi in zip(w.low, w.high)):
            raise BadRequest(f"{path}: a low bound exceeds its high bound")
        return cls(tuple(w.shape), w.low, w.high, w.dtype)


class _SpecRequestWire(Message):
    pass


@dataclass(frozen=True)
class EnvSpecRequest:
    """Asks a worker what it serves; carries only the version (an empty payload is accepted too)."""

    def encode(self) -> bytes:
        return _SpecRequestWire().encode()

    @classmethod
    def decode(cls, data: bytes) -> "EnvSpecRequest":
        if data:
            decode_as(_SpecRequestWire, data, "env_spec")
        return cls()


class _SpecWire(Message):
    worker_id: Name
    env: Name
    body: Name
    num_envs: int_in(1, MAX_BATCH)
    observation: _BoxWire
    action: _BoxWire
    max_episode_steps: int_in(1, 2**31 - 1)
    task_names: list_of(Key, 0, MAX_DIMS)
    autoreset_mode: Literal["next_step"]
    action_bounds: Literal["clip"]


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
        return _SpecWire(self.worker_id, self.env, self.body, self.num_envs, self.observation._wire(),
                         self.action._wire(), self.max_episode_steps, list(self.task_names),
                         self.autoreset_mode, self.action_bounds).encode()  # type: ignore[arg-type]

    @classmethod
    def decode(cls, data: bytes) -> "EnvSpec":
        w = decode_as(_SpecWire, data, "env_spec_reply")
        return cls(w.worker_id, w.env, w.body, w.num_envs, BoxSpec._from(w.observation, "env_spec_reply.observation"),
                   BoxSpec._from(w.action, "env_spec_reply.action"), w.max_episode_steps, w.task_names,
                   w.autoreset_mode, w.action_bounds)


# ----------------------------------------------------------------------------------- reset

class _ResetWire(Message):
    client: Name
    seq: Seq
    seeds: list_of(Union[int_in(0, MAX_SEED), None], 1, MAX_BATCH)
    tasks: list_of(Union[Task, None], 1, MAX_BATCH)


@dataclass(frozen=True)
class EnvResetRequest:
    """Reset every env: per-env seed (None: keep the env's RNG) and task (None: keep its task)."""

    client: str
    seq: int
    seeds: list[int | None]
    tasks: list[dict[str, float] | None]

    def encode(self) -> bytes:
        return _ResetWire(self.client, self.seq, list(self.seeds), list(self.tasks)).encode()

    @classmethod
    def decode(cls, data: bytes) -> "EnvResetRequest":
        w = decode_as(_ResetWire, data, "env_reset")
        _count(len(w.seeds), w.tasks, "env_reset.tasks")
        return cls(w.client, w.seq, w.seeds, w.tasks)


class _ResetReplyWire(Message):
    obs: _Array2
    infos: list_of(Info, 1, MAX_BATCH)


@dataclass(frozen=True)
class EnvResetReply:
    obs: np.ndarray  # (num_envs, obs_dim) float32
    infos: list[dict[str, Any]]

    def encode(self) -> bytes:
        return _ResetReplyWire(_to_wire(self.obs, OBS_DTYPE, _Array2), self.infos).encode()

    @classmethod
    def decode(cls, data: bytes) -> "EnvResetReply":
        w = decode_as(_ResetReplyWire, data, "env_reset_reply")
        obs = _from_wire(w.obs, OBS_DTYPE, "env_reset_reply.obs")
        _count(len(obs), w.infos, "env_reset_reply.infos")
        return cls(obs, w.infos)


# ----------------------------------------------------------------------------------- step

class _StepWire(Message, omit_defaults=True):
    client: Name
    seq: Seq
    actions: _Array2
    tasks: list_of(Union[Task, None], 1, MAX_BATCH) | None = None


@dataclass(frozen=True)
class EnvStepRequest:
    """One step of every env; ``tasks[i]`` (optional) is used if env i autoresets in this step."""

    client: str
    seq: int
    actions: np.ndarray  # (num_envs, action_dim) float32, finite
    tasks: list[dict[str, float] | None] | None = None

    def encode(self) -> bytes:
        return _StepWire(self.client, self.seq, _to_wire(self.actions, ACTION_DTYPE, _Array2),
                         None if self.tasks is None else list(self.tasks)).encode()

    @classmethod
    def decode(cls, data: bytes) -> "EnvStepRequest":
        w = decode_as(_StepWire, data, "env_step")
        actions = _from_wire(w.actions, ACTION_DTYPE, "env_step.actions")
        if not math.isfinite(actions.sum(dtype=np.float64)):  # float64 cannot overflow on float32 values
            raise BadRequest("env_step.actions contains NaN or inf")
        if w.tasks is not None:
            _count(len(actions), w.tasks, "env_step.tasks")
        return cls(w.client, w.seq, actions, w.tasks)


class _StepReplyWire(Message):
    obs: _Array2
    rewards: _Array1
    terminated: Flags
    truncated: Flags
    infos: list_of(Info, 1, MAX_BATCH)


@dataclass(frozen=True)
class EnvStepReply:
    obs: np.ndarray  # (num_envs, obs_dim) float32
    rewards: np.ndarray  # (num_envs,) float64
    terminated: list[bool]
    truncated: list[bool]
    infos: list[dict[str, Any]] = field(default_factory=list)

    def encode(self) -> bytes:
        return _StepReplyWire(_to_wire(self.obs, OBS_DTYPE, _Array2), _to_wire(self.rewards, REWARD_DTYPE, _Array1),
                              [bool(x) for x in self.terminated], [bool(x) for x in self.truncated],
                              self.infos).encode()

    @classmethod
    def decode(cls, data: bytes) -> "EnvStepReply":
        w = decode_as(_StepReplyWire, data, "env_step_reply")
        obs = _from_wire(w.obs, OBS_DTYPE, "env_step_reply.obs")
        rewards = _from_wire(w.rewards, REWARD_DTYPE, "env_step_reply.rewards")
        n = len(obs)
        for name, items in (("rewards", rewards), ("terminated", w.terminated), ("truncated", w.truncated),
                            ("infos", w.infos)):
            _count(n, items, f"env_step_reply.{name}")
        return cls(obs, rewards, w.terminated, w.truncated, w.infos)


def task_to_wire(task: Mapping[str, Any] | None) -> dict[str, float] | None:
    """A task mapping as the wire carries it (floats), or None."""
    if task is None:
        return None
    if not isinstance(task, Mapping):
        raise BadRequest(f"a task must be a mapping of parameter names to numbers, got {type(task).__name__}")
    return convert_as({str(k): (float(v) if isinstance(v, (np.floating, np.integer)) else v) for k, v in task.items()},
                      Task, "task")


__all__ = ["AUTORESET_MODE", "ACTION_BOUNDS", "BoxSpec", "EnvSpecRequest", "EnvSpec", "EnvResetRequest",
           "EnvResetReply", "EnvStepRequest", "EnvStepReply", "task_to_wire"]
