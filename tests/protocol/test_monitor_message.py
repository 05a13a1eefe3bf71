"""The monitor message: its codec (old daemons' messages, unknown fields) and what a real daemon publishes."""

from __future__ import annotations

import time

import pytest

from protocol import TeacherClient
from protocol.errors import BadRequest
from protocol.messages import MONITOR_REPORTS, MonitorMessage, MonitorReport, pack


def test_round_trip_and_compatibility():
    message = MonitorMessage("c", 12.5, {"episodes": 2}, {"bounds": {}}, [[0.1, 0.2]], daemon="d1", interval=5.0,
                             reports=[MonitorReport(2, [0.3, 0.4], -10.0, False)], clients_active=1)
    assert MonitorMessage.decode(message.encode()) == message
    # a daemon from before the added fields, and one from after with a field this side does not know
    old = pack({"v": 1, "curriculum": "c", "time": 1.0, "stats": {}, "teacher": {}, "samples": []})
    assert MonitorMessage.decode(old) == MonitorMessage("c", 1.0, {}, {}, [])
    newer = pack({"v": 1, "curriculum": "c", "time": 1.0, "stats": {}, "teacher": {}, "samples": [], "later": 3})
    assert MonitorMessage.decode(newer).curriculum == "c"
    nil = pack({"v": 1, "curriculum": "c", "time": 1.0, "stats": {}, "teacher": {}, "samples": [], "reports": None})
    assert MonitorMessage.decode(nil).reports == []
    with pytest.raises(BadRequest):
        MonitorMessage.decode(pack({"v": 1, "curriculum": "c", "time": 1.0, "stats": {}, "teacher": {},
                                    "samples": [], "reports": [{"episode": 1, "params": [float("nan")],
                                                                "return": 0.0, "success": True}]}))


def test_a_daemon_publishes_the_reports_since_its_previous_message(daemon_in_process):
    received: list[dict] = []
    endpoint, namespace = daemon_in_process.endpoint, daemon_in_process.options.namespace
    with TeacherClient("mon", connect=endpoint, namespace=namespace, report_batch_size=50) as client:
        client.wait_until_ready(10)
        client.create("random", "stump_tracks", "low", seed=0)
        client.subscribe_monitor(received.append)
        tasks = client.sample_tasks(300)
        for i, task in enumerate(tasks):
            client.report_episode(task, float(i), length=10)
        client.flush()
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and not (received and received[-1]["stats"]["episodes"] == 300):
            time.sleep(0.05)
    messages = [MonitorMessage.decode(pack(m)) for m in received]
    last = messages[-1]
    assert last.daemon == daemon_in_process.daemon_id and last.interval == 0.5 and last.clients_active == 1
    reports = [r for m in messages for r in m.reports]
    episodes = [r.episode for r in reports]
    assert episodes == sorted(set(episodes)) and episodes[-1] == 300  # never twice, the newest last
    assert all(len(m.reports) <= MONITOR_REPORTS for m in messages)
    for r in reports:  # each names the task's env parameters and its return
        assert r.params == tasks[r.episode - 1].params.tolist() and r.episodic_return == float(r.episode - 1)
        assert r.success is (r.episodic_return > 230)  # the daemon's default rule
