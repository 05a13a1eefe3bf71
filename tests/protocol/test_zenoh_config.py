"""A zenoh config file under SessionOptions and ``--zenoh-config``: it wins over our defaults, explicit
settings win over it, a disagreement or a bad file is a one-line error, and a real daemon and client
configured by files alone talk to each other."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

from protocol import TeacherClient
from protocol.service_process import ServiceProcess, free_tcp_port
from protocol.session import SessionOptions, session_config


def _value(conf, key):
    return json.loads(conf.get_json(key))


def _write(path: Path, text: str) -> str:
    path.write_text(text)
    return str(path)


def test_what_the_file_sets_wins_over_the_defaults(tmp_path):
    path = _write(tmp_path / "z.json5", """{
      // JSON5: comments, unquoted keys, trailing commas
      mode: "client",
      namespace: "from-file",
      connect: { endpoints: ["tcp/127.0.0.1:7999"], timeout_ms: 900, retry: { period_init_ms: 7 } },
      listen: { endpoints: ["tcp/127.0.0.1:7998"] },
      scouting: { multicast: { enabled: true } },
    }""")
    conf = session_config(SessionOptions(config_file=path, default_listen=["tcp/127.0.0.1:7447"],
                                         default_connect=["tcp/127.0.0.1:7447"]))
    assert _value(conf, "mode") == "client"
    assert _value(conf, "namespace") == "from-file"
    assert _value(conf, "connect/endpoints") == ["tcp/127.0.0.1:7999"]
    assert _value(conf, "listen/endpoints") == ["tcp/127.0.0.1:7998"]
    assert _value(conf, "connect/timeout_ms") == 900
    assert _value(conf, "connect/retry")["period_init_ms"] == 7
    assert _value(conf, "scouting/multicast/enabled") is True
    # what the file leaves out still gets our defaults
    assert _value(conf, "listen/retry")["period_max_ms"] == 500
    assert _value(conf, "connect/exit_on_failure") is False


def test_a_file_that_sets_nothing_we_default_keeps_every_default(tmp_path):
    path = _write(tmp_path / "z.json", json.dumps({"transport": {"link": {"tx": {"batch_size": 8192}}}}))
    conf = session_config(SessionOptions(config_file=path, default_listen=["tcp/127.0.0.1:7447"]))
    assert _value(conf, "transport/link/tx/batch_size") == 8192
    assert _value(conf, "mode") == "peer"
    assert _value(conf, "listen/endpoints") == ["tcp/127.0.0.1:7447"]
    assert _value(conf, "connect/endpoints") == []
    assert _value(conf, "scouting/multicast/enabled") is False
    assert _value(conf, "connect/timeout_ms") == 100


def test_without_a_file_the_defaults_are_loopback_peer_without_multicast():
    conf = session_config(SessionOptions(default_listen=["tcp/127.0.0.1:7447"]))
    assert _value(conf, "mode") == "peer"
    assert _value(conf, "listen/endpoints") == ["tcp/127.0.0.1:7447"]
    assert _value(conf, "scouting/multicast/enabled") is False
    assert _value(session_config(SessionOptions()), "listen/endpoints") == []  # a client listens nowhere


def test_explicit_settings_win_over_the_file_where_it_is_silent_or_agrees(tmp_path):
    path = _write(tmp_path / "z.yaml", "mode: peer\n"
                                       "listen:\n  endpoints: ['tcp/127.0.0.1:7001', 'tcp/127.0.0.1:7002']\n"
                                       "transport:\n  link:\n    tx:\n      lease: 10000\n")
    conf = session_config(SessionOptions(
        config_file=path, mode="peer", listen=["tcp/127.0.0.1:7002", "tcp/127.0.0.1:7001"],
        connect=["tcp/127.0.0.1:7003"], namespace="given", multicast_scouting=True, lease_ms=500,
        default_listen=["tcp/127.0.0.1:7447"], extra={"connect/timeout_ms": 250}))
    assert _value(conf, "listen/endpoints") == ["tcp/127.0.0.1:7002", "tcp/127.0.0.1:7001"]
    assert _value(conf, "connect/endpoints") == ["tcp/127.0.0.1:7003"]
    assert _value(conf, "namespace") == "given"
    assert _value(conf, "scouting/multicast/enabled") is True
    # a file value equal to zenoh's own default counts as not set: the explicit lease applies
    assert _value(conf, "transport/link/tx/lease") == 500
    assert _value(conf, "connect/timeout_ms") == 250


def test_a_mode_dependent_list_in_the_file_is_read_for_the_sessions_mode(tmp_path):
    path = _write(tmp_path / "z.json5", '{listen: {endpoints: {peer: ["tcp/127.0.0.1:7001"], '
                                        'router: ["tcp/127.0.0.1:7002"]}}}')
    session_config(SessionOptions(config_file=path, listen=["tcp/127.0.0.1:7001"]))
    with pytest.raises(ValueError, match="listen/endpoints"):
        session_config(SessionOptions(config_file=path, listen=["tcp/127.0.0.1:7001"], mode="router"))


@pytest.mark.parametrize("file_text, options, key, in_file, given", [
    ('{listen: {endpoints: ["tls/127.0.0.1:7447"]}}', {"listen": ["tcp/127.0.0.1:7447"]},
     "listen/endpoints", '["tls/127.0.0.1:7447"]', '["tcp/127.0.0.1:7447"]'),
    ('{connect: {endpoints: ["tcp/10.0.0.1:7447"]}}', {"connect": ["tcp/127.0.0.1:7447"]},
     "connect/endpoints", '["tcp/10.0.0.1:7447"]', '["tcp/127.0.0.1:7447"]'),
    ('{mode: "client"}', {"mode": "router"}, "mode", '"client"', '"router"'),
    ('{namespace: "a"}', {"namespace": "b"}, "namespace", '"a"', '"b"'),
    ('{scouting: {multicast: {enabled: true}}}', {"multicast_scouting": False},
     "scouting/multicast/enabled", "true", "false"),
    ('{transport: {auth: {usrpwd: {user: "alice", password: "x"}}}}',
     {"extra": {"transport/auth/usrpwd/user": "bob"}}, "transport/auth/usrpwd/user", '"alice"', '"bob"'),
])
def test_an_explicit_setting_that_disagrees_with_the_file_is_a_conflict(tmp_path, file_text, options, key,
                                                                         in_file, given):
    path = _write(tmp_path / "z.json5", file_text)
    with pytest.raises(ValueError) as raised:
        SessionOptions(config_file=path, **options)  # checked at construction, before any port is bound
    message = str(raised.value)
    assert "\n" not in message
    assert key in message and in_file in message and given in message and path in message


@pytest.mark.parametrize("name, text, words", [
    ("missing.json5", None, "no such file"),
    ("broken.json5", "{listen: ", "does not parse"),
    ("unknown.json5", "{no_such_option: 1}", "no_such_option"),
    ("config.txt", "{}", "does not parse"),
])
def test_a_missing_or_unparsable_file_is_a_one_line_error_naming_it(tmp_path, name, text, words):
    path = tmp_path / name
    if text is not None:
        path.write_text(text)
    with pytest.raises(ValueError) as raised:
        SessionOptions(config_file=str(path))
    message = str(raised.value)
    assert "\n" not in message and str(path) in message and words in message


def _tma(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tma", *args], capture_output=True, text=True, timeout=timeout)


def test_the_cli_reports_a_conflict_in_one_line_with_exit_code_2(tmp_path):
    path = _write(tmp_path / "z.json5", '{listen: {endpoints: ["tls/127.0.0.1:7447"]}}')
    result = _tma("teacher", "serve", "--ephemeral", "--zenoh-config", path, "--listen", "tcp/127.0.0.1:7447")
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "listen/endpoints" in lines[0] and "tls/127.0.0.1:7447" in lines[0], result.stderr
    result = _tma("router", "--zenoh-config", str(tmp_path / "absent.json5"))
    assert result.returncode == 2 and "absent.json5" in result.stderr and len(result.stderr.strip().splitlines()) == 1


class _Command(ServiceProcess):
    what = "service"

    def __init__(self, cmd: list[str], log_path: Path):
        super().__init__(log_path)
        self.cmd = cmd

    def command(self) -> list[str]:
        return self.cmd


def test_a_daemon_and_a_client_configured_by_files_alone_serve_a_sample(tmp_path, namespace):
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    daemon_file = _write(tmp_path / "daemon.json5",
                         json.dumps({"listen": {"endpoints": [endpoint]}, "namespace": namespace}))
    client_file = _write(tmp_path / "client.json5",
                         json.dumps({"connect": {"endpoints": [endpoint]}, "namespace": namespace}))
    daemon = _Command([sys.executable, "-m", "tma", "teacher", "serve", "--ephemeral", "--log-level", "WARNING",
                       "--zenoh-config", daemon_file], tmp_path / "daemon.log").start()
    try:
        with TeacherClient("from-files", session_options=SessionOptions(config_file=client_file),
                           retry_deadline=20.0) as client:
            client.wait_until_ready(20.0)
            client.create("random", "stump_tracks", "low", seed=3)
            task = client.sample_task()
            assert set(task.named) == {"stump_height", "obstacle_spacing"}
            client.report_episode(task, 10.0)
            client.flush()
            assert client.stats()["episodes"] == 1
    finally:
        daemon.kill()


@pytest.mark.parametrize("argv", [
    ["teacher", "serve", "--ephemeral"],
    ["teacher", "info"],
    ["env", "serve"],
    ["router"],
    ["student", "train", "--teacher-curriculum", "c", "--steps", "10", "--run-dir", "RUN"],
    ["bench", "worker", "stump_tracks", "--profile", "smoke", "--run-dir", "RUN", "--connect", "tcp/127.0.0.1:1"],
    ["bench", "run", "stump_tracks", "--profile", "smoke", "--run-dir", "RUN"],
    pytest.param(["dashboard"], marks=pytest.mark.skipif(importlib.util.find_spec("starlette") is None,
                                                          reason="the dashboard extra is not installed")),
])
def test_every_command_that_joins_the_bus_takes_the_file_and_names_a_missing_one(tmp_path, capsys, argv):
    from tma.cli import main

    missing = str(tmp_path / "absent.json5")
    argv = [str(tmp_path / "run") if arg == "RUN" else arg for arg in argv]
    assert main([*argv, "--zenoh-config", missing]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and missing in err and "no such file" in err, err


def test_the_conformance_kit_takes_the_file(tmp_path, capsys):
    from protocol.conformance import main

    assert main(["--zenoh-config", str(tmp_path / "absent.json5")]) == 2
    assert "absent.json5" in capsys.readouterr().err


def test_the_benchmark_passes_the_file_to_every_student(tmp_path):
    from benchmark.launcher.job import JobOptions, student_command

    spec = {"curriculum_name": "c", "env": "stump_tracks", "body": "classic_bipedal", "algo": "sac",
            "steps": 1000, "seed": 0, "eval_every": 0, "monitor_every": 0, "reset_every": 0}
    cmd = student_command(spec, tmp_path, JobOptions(connect=["tcp/127.0.0.1:1"], zenoh_config="/etc/z.json5"),
                          resume=False)
    assert cmd[cmd.index("--zenoh-config") + 1] == "/etc/z.json5"
    assert "--zenoh-config" not in student_command(spec, tmp_path, JobOptions(connect=["tcp/127.0.0.1:1"]), False)


def test_teacher_info_that_cannot_join_the_bus_says_so_in_one_line(tmp_path):
    """A client-mode file whose router is down: zenoh.open raises, the CLI prints one line, exit 1."""
    config = _write(tmp_path / "client.json5",
                    f'{{ mode: "client", connect: {{ endpoints: ["tcp/127.0.0.1:{free_tcp_port()}"] }} }}')
    out = _tma("teacher", "info", "--zenoh-config", config, "--timeout", "2")
    assert out.returncode == 1 and out.stdout == ""
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tma teacher info: cannot join the bus")
