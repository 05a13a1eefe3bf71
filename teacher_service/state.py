"""Lossless serialisation of teacher state (numpy arrays, RNG states) to msgpack bytes.

Teachers return plain Python structures from ``state_dict()``; they may contain numpy arrays,
numpy scalars and integers wider than 64 bits (numpy's PCG64 state).  ``pack_state`` turns such a
structure into bytes and ``unpack_state`` restores it exactly, so a restored teacher continues
bit-for-bit; ``pack_state_pieces`` gives the same bytes in pieces, arrays as views of their data
(for a writer that should neither hold the GIL nor copy a large state while it writes one).
``state_digest`` gives a stable hash of a state, used to compare two teachers.
"""

from __future__ import annotations

import hashlib
import struct
from typing import Any, Iterator

import msgpack
import numpy as np

_NDARRAY = 1
_BIGINT = 2
_TUPLE = 3


def _default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        if obj.dtype == object:
            raise TypeError("object arrays cannot be part of a teacher state")
        arr = np.ascontiguousarray(obj)
        header = msgpack.packb([arr.dtype.str, list(arr.shape)])
        return msgpack.ExtType(_NDARRAY, header + arr.tobytes())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, int):  # only reached for ints msgpack cannot hold natively
        return msgpack.ExtType(_BIGINT, str(obj).encode())
    if isinstance(obj, tuple):
        return msgpack.ExtType(_TUPLE, pack_state(list(obj)))
    raise TypeError(f"cannot serialise {type(obj).__name__} in a teacher state")


def _ext_hook(code: int, data: bytes) -> Any:
    if code == _NDARRAY:
        unpacker = msgpack.Unpacker(raw=False)
        unpacker.feed(data)
        dtype, shape = unpacker.unpack()
        offset = unpacker.tell()
        return np.frombuffer(data[offset:], dtype=np.dtype(dtype)).reshape(shape).copy()
    if code == _BIGINT:
        return int(data.decode())
    if code == _TUPLE:
        return tuple(unpack_state(data))
    return msgpack.ExtType(code, data)


def _big_ints_to_ext(obj: Any) -> Any:
    """msgpack packs ints natively only within [-2**63, 2**64); wrap the others first."""
    if isinstance(obj, bool):
        return obj
    if isinstance(obj, int) and not (-(2**63) <= obj < 2**64):
        return msgpack.ExtType(_BIGINT, str(obj).encode())
    if isinstance(obj, dict):
        return {k: _big_ints_to_ext(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_big_ints_to_ext(v) for v in obj]
    if isinstance(obj, tuple):
        return msgpack.ExtType(_TUPLE, pack_state([_big_ints_to_ext(v) for v in obj]))
    return obj


def pack_state(state: Any) -> bytes:
    """Serialise a teacher state structure to bytes, losslessly."""
    return msgpack.packb(_big_ints_to_ext(state), default=_default, use_bin_type=True, strict_types=True)


def pack_state_pieces(state: Any) -> Iterator[bytes | memoryview]:
    """``pack_state(state)`` in pieces that concatenate to exactly its bytes: a dict's keys and values
    one by one, and an array's data as a view of the array (no copy; the array must not change
    until the pieces are written)."""
    if type(state) is dict:  # exactly dict: pack_state (strict types) packs nothing else as a map
        yield msgpack.Packer().pack_map_header(len(state))
        for key, value in state.items():
            yield pack_state(key)
            yield from pack_state_pieces(value)
    elif type(state) is np.ndarray and state.dtype != object:
        arr = np.ascontiguousarray(state)
        header = msgpack.packb([arr.dtype.str, list(arr.shape)])
        yield _ext_header(_NDARRAY, len(header) + arr.nbytes) + header
        yield memoryview(arr.reshape(-1).view(np.uint8))
    else:
        yield pack_state(state)


def _ext_header(code: int, length: int) -> bytes:
    """The msgpack ext header msgpack itself writes for ``length`` bytes of type ``code``."""
    fixed = {1: 0xD4, 2: 0xD5, 4: 0xD6, 8: 0xD7, 16: 0xD8}.get(length)
    if fixed is not None:
        return struct.pack(">Bb", fixed, code)
    if length < 2**8:
        return struct.pack(">BBb", 0xC7, length, code)
    if length < 2**16:
        return struct.pack(">BHb", 0xC8, length, code)
    return struct.pack(">BIb", 0xC9, length, code)


def unpack_state(data: bytes) -> Any:
    """Inverse of :func:`pack_state`."""
    return msgpack.unpackb(data, ext_hook=_ext_hook, raw=False, strict_map_key=False)


def state_digest(state: Any) -> str:
    """A short, stable hex digest of a state structure (equal states give equal digests)."""
    return hashlib.sha256(pack_state(state)).hexdigest()[:32]


def rng_state(rng: np.random.Generator) -> dict:
    """The complete state of a numpy Generator, as a serialisable dict."""
    return rng.bit_generator.state


def rng_from_state(state: dict) -> np.random.Generator:
    """A numpy Generator restored from :func:`rng_state` output."""
    name = state["bit_generator"]
    bit_generator = getattr(np.random, name)()
    bit_generator.state = state
    return np.random.Generator(bit_generator)
