"""A daemon and a learner that only know a router (client mode) still talk to each other."""

from __future__ import annotations

import subprocess
import sys

from protocol import SessionOptions, TeacherClient
from teacher_service.daemon import TeacherDaemon
from teacher_service.launcher import free_tcp_port


def test_daemon_and_client_in_client_mode_communicate_through_a_router(tmp_path, namespace):
    port = free_tcp_port()
    router = subprocess.Popen([sys.executable, "-m", "tma", "router", "--listen", f"tcp/127.0.0.1:{port}",
                               "--namespace", namespace], stdout=subprocess.PIPE)
    try:
        assert b"router ready" in router.stdout.readline()
        endpoint = f"tcp/127.0.0.1:{port}"
        daemon_options = SessionOptions(connect=[endpoint], mode="client", namespace=namespace)
        with TeacherDaemon(daemon_options, tmp_path / "state", fit_workers=0):
            client_options = SessionOptions(connect=[endpoint], mode="client", namespace=namespace)
            with TeacherClient("routed", session_options=client_options) as client:
                assert client.wait_until_ready(10)
                client.create("random", "stump_tracks", seed=3)
                task = client.sample_task()
                client.report_episode(task, 10.0)
                assert client.stats()["episodes"] == 1
    finally:
        router.terminate()
        assert router.wait(timeout=20) == 0
