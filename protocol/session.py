"""Zenoh session configuration: loopback-only peers by default, everything explicit.

``zenoh.Config()`` on its own listens on every interface and scouts by UDP multicast, so unrelated
programs on a host find each other.  :func:`session_config` never relies on those defaults: the
mode, listen and connect endpoints, the reconnection retry block and multicast scouting are always
set.  ``namespace`` (zenoh's own option) prefixes every key on the wire, which keeps parallel runs
and tests apart.  Exposing a daemon beyond loopback is an explicit choice (``listen`` on another
address; zenoh TLS and authentication through ``extra`` settings or a config file).
"""

from __future__ import annotations

import json
import threading
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import zenoh

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
MODES = ("peer", "client", "router")
_log_init = threading.Lock()
_log_ready = False


@dataclass(frozen=True)
class SessionOptions:
    """What a process needs to join the bus."""

    listen: Sequence[str] = ()
    connect: Sequence[str] = ()
    mode: str = "peer"
    namespace: str | None = None
    multicast_scouting: bool = False
    lease_ms: int | None = None
    config_file: str | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"zenoh mode must be one of {MODES}, got {self.mode!r}")
        for endpoint in (*self.listen, *self.connect):
            if not isinstance(endpoint, str) or "/" not in endpoint:
                raise ValueError(f"invalid zenoh endpoint {endpoint!r} (expected e.g. {DEFAULT_ENDPOINT})")
        if self.namespace is not None and (not self.namespace or any(c in self.namespace for c in "*$?#")
                                           or self.namespace.startswith("/") or self.namespace.endswith("/")):
            raise ValueError(f"invalid namespace {self.namespace!r}")


def session_config(options: SessionOptions) -> zenoh.Config:
    """An explicit zenoh config for ``options`` (see the module docstring)."""
    conf = zenoh.Config.from_file(options.config_file) if options.config_file else zenoh.Config()
    retry = {"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 2}
    settings: dict[str, Any] = {
        "mode": options.mode,
        "listen/endpoints": list(options.listen),
        "connect/endpoints": list(options.connect),
        "connect/retry": retry,
        "listen/retry": retry,
        # A short first attempt; endpoints that are not up yet keep being retried in the background.
        "connect/timeout_ms": 100,
        "connect/exit_on_failure": False,
        "scouting/multicast/enabled": options.multicast_scouting,
    }
    if options.namespace:
        settings["namespace"] = options.namespace
    if options.lease_ms is not None:
        settings["transport/link/tx/lease"] = options.lease_ms
    settings.update(options.extra)
    for key, value in settings.items():
        conf.insert_json5(key, json.dumps(value))
    return conf


def open_session(options: SessionOptions) -> zenoh.Session:
    """Open a session; the caller must close it (``with`` or try/finally) or the process hangs at exit."""
    _init_logging()
    return zenoh.open(session_config(options))


def _init_logging() -> None:
    global _log_ready
    with _log_init:
        if not _log_ready:
            zenoh.init_log_from_env_or("error")  # RUST_LOG=warn shows more
            _log_ready = True
