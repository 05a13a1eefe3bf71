"""Every zenoh key expression of protocol v1, built in one place, and the two ACL roles over them.

Layout (``<root>`` defaults to ``tma``; zenoh's own ``namespace`` option may prefix it further)::

    <root>/v1/daemon/<daemon_id>/info          queryable: daemon identity, curricula, teachers
    <root>/v1/teacher/<curriculum>/control     queryable: describe / stats (read only)
    <root>/v1/teacher/<curriculum>/admin       queryable: create / delete / snapshot
    <root>/v1/teacher/<curriculum>/sample      queryable: a batch of tasks
    <root>/v1/teacher/<curriculum>/report      queryable: a batch of episode reports, acknowledged
    <root>/v1/teacher/<curriculum>/release     queryable: tasks a client will never report (abandoned episodes)
    <root>/v1/teacher/<curriculum>/step        put: batched per-step records
    <root>/v1/teacher/<curriculum>/monitor     publication: stats and non-exploratory samples
    <root>/v1/student/<client>/value           queryable a student declares: value estimates (SPDL)
    <root>/v1/alive/teacher/<daemon_id>        liveliness token of a daemon
    <root>/v1/alive/env/<worker_id>            liveliness token of an env worker
    <root>/v1/env/<env_id>/{spec,reset,step}   env workers

An ACL sees keys, never payloads, so every op a role may not perform has a key of its own.
:meth:`Keys.role` gives each role's allow-list of key expressions: ``learner`` (train against a
curriculum: sample, report, release, step, the read-only control key, monitor, daemon info, its
value endpoint, daemon liveliness) and ``admin`` (the admin key).  A process that creates its own
curriculum and then trains needs both.  The ``*_any`` builders are patterns for declarations and
ACL rules: a daemon refuses a query whose key holds a wildcard.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

PROTOCOL_VERSION = 1
DEFAULT_ROOT = "tma"
NAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.\-]{0,63}$")

TEACHER_OPS = ("control", "admin", "sample", "report", "release", "step", "monitor")
STUDENT_OPS = ("value",)
LEARNER_TEACHER_OPS = ("sample", "report", "release", "step", "control", "monitor")
ROLES = ("learner", "admin")


def check_name(name: str, what: str = "name") -> str:
    """A curriculum, daemon, client or env id: 1-64 of [A-Za-z0-9_.-], not starting with . or -."""
    if not isinstance(name, str) or not NAME_RE.match(name):
        raise ValueError(f"invalid {what} {name!r}: use 1-64 characters from A-Z a-z 0-9 _ . - "
                         "(not starting with '.' or '-')")
    return name


@dataclass(frozen=True)
class Keys:
    """Key expressions under one root."""

    root: str = DEFAULT_ROOT

    def __post_init__(self) -> None:
        if not self.root or any(c in self.root for c in "*$?#") or self.root.startswith("/") or self.root.endswith("/"):
            raise ValueError(f"invalid key root {self.root!r}")

    @property
    def base(self) -> str:
        return f"{self.root}/v{PROTOCOL_VERSION}"

    def teacher(self, curriculum: str, op: str) -> str:
        if op not in TEACHER_OPS:
            raise ValueError(f"unknown teacher op {op!r}")
        return f"{self.base}/teacher/{check_name(curriculum, 'curriculum name')}/{op}"

    def teacher_any(self, op: str) -> str:
        """The wildcard a daemon serves: every curriculum's ``op`` key."""
        if op not in TEACHER_OPS:
            raise ValueError(f"unknown teacher op {op!r}")
        return f"{self.base}/teacher/*/{op}"

    def curriculum_of(self, key: str) -> str:
        """The curriculum chunk of a teacher key (inverse of :meth:`teacher`)."""
        prefix = f"{self.base}/teacher/"
        if not key.startswith(prefix):
            raise ValueError(f"not a teacher key: {key!r}")
        return key[len(prefix):].split("/", 1)[0]

    def student(self, client: str, op: str) -> str:
        """A key a student (identified by its client id) serves, e.g. its value estimator."""
        if op not in STUDENT_OPS:
            raise ValueError(f"unknown student op {op!r}")
        return f"{self.base}/student/{check_name(client, 'client id')}/{op}"

    def daemon_info(self, daemon_id: str) -> str:
        return f"{self.base}/daemon/{check_name(daemon_id, 'daemon id')}/info"

    def daemon_info_any(self) -> str:
        return f"{self.base}/daemon/*/info"

    def alive_teacher(self, daemon_id: str) -> str:
        return f"{self.base}/alive/teacher/{check_name(daemon_id, 'daemon id')}"

    def alive_teacher_any(self) -> str:
        return f"{self.base}/alive/teacher/*"

    def alive_env(self, worker_id: str) -> str:
        return f"{self.base}/alive/env/{check_name(worker_id, 'worker id')}"

    def alive_env_any(self) -> str:
        return f"{self.base}/alive/env/*"

    def role(self, role: str, curriculum: str = "*", client: str = "*") -> tuple[str, ...]:
        """The key expressions ``role`` needs, for one curriculum (and client id) or all (``*``)."""
        cur = "*" if curriculum == "*" else check_name(curriculum, "curriculum name")
        teacher = f"{self.base}/teacher/{cur}"
        if role == "admin":
            return (f"{teacher}/admin",)
        if role != "learner":
            raise ValueError(f"unknown role {role!r}: use one of {ROLES}")
        student = "*" if client == "*" else check_name(client, "client id")
        return (*(f"{teacher}/{op}" for op in LEARNER_TEACHER_OPS), self.daemon_info_any(),
                f"{self.base}/student/{student}/value", self.alive_teacher_any())

    def env(self, env_id: str, op: str) -> str:
        if op not in ("spec", "reset", "step"):
            raise ValueError(f"unknown env op {op!r}")
        return f"{self.base}/env/{check_name(env_id, 'env id')}/{op}"
