"""Protocol v1 of the TeachMyAgent bus: keys, messages, errors, session config and the client SDK."""

from .client import TeacherClient
from .errors import (BadRequest, CurriculumExists, ErrorCode, InternalError, InvalidConfig, TeacherError,
                     TeacherUnavailable, UnknownCurriculum, UnknownTask, UnknownTeacher, VersionMismatch)
from .keys import PROTOCOL_VERSION, Keys
from .session import DEFAULT_ENDPOINT, SessionOptions, open_session, session_config
from .task import Task

__all__ = [
    "PROTOCOL_VERSION", "DEFAULT_ENDPOINT", "Keys", "SessionOptions", "Task", "TeacherClient", "open_session",
    "session_config", "ErrorCode", "TeacherError", "BadRequest", "VersionMismatch", "UnknownCurriculum",
    "CurriculumExists", "UnknownTeacher", "InvalidConfig", "UnknownTask", "InternalError", "TeacherUnavailable",
]
