"""Silence is not an outage: while a daemon is alive, a request nothing answers fails within seconds
with the likely causes; with no daemon alive, or a daemon that is merely slow, the client keeps
retrying until its deadline.  Real daemons and real zenoh sessions on loopback."""

from __future__ import annotations

import threading
import time

import pytest

from protocol import SessionOptions, TeacherClient, TeacherUnavailable, open_session
from protocol.keys import Keys
from protocol.messages import encode_reply
from teacher_service.launcher import free_tcp_port

CAUSES = ("ACL", "namespace", "no daemon serving that key")


def test_a_key_no_daemon_serves_fails_fast_while_a_daemon_is_alive(daemon_in_process):
    with TeacherClient("x", connect=daemon_in_process.endpoint, namespace=daemon_in_process.options.namespace,
                       retry_deadline=60) as client:
        assert client.wait_until_ready(10) == [daemon_in_process.daemon_id]
        started = time.monotonic()
        with pytest.raises(TeacherUnavailable) as info:
            client.daemon_info("a-daemon-elsewhere")  # this daemon declares only its own info key
        assert time.monotonic() - started < 10
        message = str(info.value)
        assert "tma/v1/daemon/a-daemon-elsewhere/info" in message and daemon_in_process.daemon_id in message
        assert all(cause in message for cause in CAUSES), message
        assert client.daemon_info(daemon_in_process.daemon_id)["daemon_id"] == daemon_in_process.daemon_id


def test_an_admin_op_a_daemon_does_not_serve_fails_fast(namespace):
    """A peer whose token is visible but which serves no admin key (e.g. a daemon that predates it)."""
    port = free_tcp_port()
    with open_session(SessionOptions(listen=[f"tcp/127.0.0.1:{port}"], namespace=namespace)) as peer:
        token = peer.liveliness().declare_token(Keys().alive_teacher("old-daemon"))
        with TeacherClient("c1", connect=f"tcp/127.0.0.1:{port}", namespace=namespace, retry_deadline=60,
                           unanswered_timeout=1.0) as client:
            client.wait_until_ready(10)
            started = time.monotonic()
            with pytest.raises(TeacherUnavailable, match="tma/v1/teacher/c1/admin.*old-daemon.*ACL"):
                client.create("random", "stump_tracks")
            assert 1.0 <= time.monotonic() - started < 5
        token.undeclare()


def test_with_no_daemon_alive_the_client_retries_until_its_deadline(namespace):
    with TeacherClient("x", connect=f"tcp/127.0.0.1:{free_tcp_port()}", namespace=namespace,
                       retry_deadline=2.0, unanswered_timeout=0.2) as client:
        started = time.monotonic()
        with pytest.raises(TeacherUnavailable, match="no daemon answered within 2.0 s"):
            client.describe()
        assert time.monotonic() - started >= 1.4


def test_a_slow_daemon_is_retried_not_given_up_on(namespace):
    """Queries that time out at a live queryable are a busy daemon, not a refusal."""
    port = free_tcp_port()
    keys = Keys()
    calls = []

    def on_query(query) -> None:
        calls.append(time.monotonic())
        if len(calls) <= 3:
            time.sleep(0.8)  # past the client's request timeout: this try times out
            return
        query.reply(query.key_expr, encode_reply({"daemon_id": "slow", "curricula": []}))

    with open_session(SessionOptions(listen=[f"tcp/127.0.0.1:{port}"], namespace=namespace)) as peer:
        queryable = peer.declare_queryable(keys.daemon_info("slow"), on_query)
        token = peer.liveliness().declare_token(keys.alive_teacher("slow"))
        with TeacherClient("x", connect=f"tcp/127.0.0.1:{port}", namespace=namespace, request_timeout=0.5,
                           retry_deadline=30, unanswered_timeout=0.5) as client:
            client.wait_until_ready(10)
            assert client.daemon_info("slow")["daemon_id"] == "slow"
        assert len(calls) >= 4
        token.undeclare()
        queryable.undeclare()


def test_a_daemon_that_comes_back_is_waited_for(namespace):
    """Silence while no daemon is alive is an outage: a request sent then is answered once one starts."""
    from teacher_service.daemon import TeacherDaemon
    port = free_tcp_port()
    result: dict = {}
    with TeacherClient("late", connect=f"tcp/127.0.0.1:{port}", namespace=namespace, retry_deadline=30,
                       unanswered_timeout=0.5) as client:
        def ask() -> None:
            try:
                result["info"] = client.daemon_info("late-daemon")
            except Exception as exc:  # reported below
                result["error"] = exc
        thread = threading.Thread(target=ask)
        thread.start()
        time.sleep(2.0)  # four unanswered_timeouts with nobody there
        daemon = TeacherDaemon(SessionOptions(listen=[f"tcp/127.0.0.1:{port}"], namespace=namespace), None,
                               daemon_id="late-daemon").start()
        try:
            thread.join(20)
        finally:
            daemon.stop()
    assert "error" not in result, result.get("error")
    assert result["info"]["daemon_id"] == "late-daemon"
