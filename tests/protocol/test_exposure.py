"""Exposure beyond loopback: :func:`exposure_warning` over resolved configs, the WARNING the services
log when they listen on the network unprotected, and the sockets a daemon with default options really
holds (only loopback TCP listeners, no multicast scouting socket)."""

from __future__ import annotations

import ipaddress
import os
import re
import sys
from pathlib import Path

import pytest

from protocol.service_process import ServiceProcess, free_tcp_port
from protocol.session import SessionOptions, config_dict, exposure_warning, session_config
from teacher_service.launcher import DaemonProcess

SCOUTING_PORT = 7446
TCP_LISTEN = "0A"


def _warning(**options) -> str | None:
    return exposure_warning(config_dict(session_config(SessionOptions(**options))))


@pytest.mark.parametrize("listen", [
    [], ["tcp/127.0.0.1:7447"], ["tcp/127.0.0.2:7447"], ["tcp/[::1]:7447"], ["tcp/localhost:7447"],
    ["udp/127.0.0.1:7447"], ["ws/127.0.0.1:7447#iface=lo"], ["unixsock-stream//tmp/tma.sock"],
    ["tls/0.0.0.0:7447"], ["quic/192.168.1.5:7447"], ["tls/[::]:7447", "tcp/127.0.0.1:7448"],
])
def test_loopback_and_tls_listeners_are_not_exposed(listen):
    assert _warning(listen=listen) is None


@pytest.mark.parametrize("listen, shown", [
    (["tcp/0.0.0.0:7447"], "tcp/0.0.0.0:7447"),
    (["tcp/[::]:7447"], "tcp/[::]:7447"),
    (["tcp/192.168.1.5:7447?rel=1"], "tcp/192.168.1.5:7447?rel=1"),
    (["tcp/teacher-host:7447"], "tcp/teacher-host:7447"),
    (["tls/0.0.0.0:7447", "ws/10.0.0.2:8000"], "ws/10.0.0.2:8000"),
])
def test_a_plain_listener_beyond_loopback_is_exposed(listen, shown):
    warning = _warning(listen=listen)
    assert warning is not None and shown in warning and "docs/security.md" in warning
    assert "tls/0.0.0.0:7447" not in warning


def test_authentication_or_tls_only_links_cover_a_network_listener():
    exposed = ["tcp/0.0.0.0:7447"]
    assert _warning(listen=exposed, extra={"transport/auth/usrpwd/dictionary_file": "/etc/tma/users"}) is None
    assert _warning(listen=exposed, extra={"transport/auth/usrpwd": {"user": "a", "password": "b"}}) is None
    assert _warning(listen=exposed, extra={"transport/auth/usrpwd/user": "a"}) is not None  # no password
    assert _warning(listen=exposed, extra={"transport/link/protocols": ["tls", "quic"]}) is None
    assert _warning(listen=exposed, extra={"transport/link/protocols": ["tls", "tcp"]}) is not None


def test_multicast_scouting_is_exposure_and_zenohs_null_default_counts_as_on():
    assert "multicast" in _warning(listen=["tcp/127.0.0.1:7447"], multicast_scouting=True)
    assert "multicast" in exposure_warning({"mode": "peer", "listen": {"endpoints": []}})
    assert exposure_warning({"mode": "peer", "listen": {"endpoints": []},
                             "scouting": {"multicast": {"enabled": False}}}) is None


def test_the_endpoints_of_a_mode_dependent_list_are_those_of_the_mode():
    config = {"mode": "router", "listen": {"endpoints": {"peer": ["tcp/0.0.0.0:1"], "router": ["tcp/127.0.0.1:2"]}},
              "scouting": {"multicast": {"enabled": False}}}
    assert exposure_warning(config) is None
    assert "tcp/0.0.0.0:1" in exposure_warning({**config, "mode": "peer"})


class _Command(ServiceProcess):
    what = "service"

    def __init__(self, cmd: list[str], log_path: Path):
        super().__init__(log_path)
        self.cmd = cmd

    def command(self) -> list[str]:
        return self.cmd


@pytest.mark.parametrize("service", [pytest.param("daemon", marks=pytest.mark.slow), "router"])  # same path: open_session
def test_a_service_listening_on_every_interface_logs_a_warning_at_start(tmp_path, namespace, service):
    port, log = free_tcp_port(), tmp_path / f"{service}.log"
    if service == "daemon":
        process = DaemonProcess(port, None, namespace=namespace, host="0.0.0.0", log_path=log)
    else:
        process = _Command([sys.executable, "-m", "tma", "router", "--listen", f"tcp/0.0.0.0:{port}",
                            "--namespace", namespace], log)
    process.start()
    try:
        text = log.read_text()
    finally:
        process.kill()
    assert re.search(rf"WARNING .*tcp/0\.0\.0\.0:{port} without TLS or authentication.*docs/security\.md", text), text


def _socket_inodes(pid: int) -> set[int]:
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except FileNotFoundError:  # closed meanwhile
            continue
        match = re.fullmatch(r"socket:\[(\d+)\]", target)
        if match:
            inodes.add(int(match[1]))
    return inodes


def _address(hex_address: str) -> tuple[ipaddress.IPv4Address | ipaddress.IPv6Address, int]:
    """``0100007F:1D17`` or the 32-digit IPv6 form: the address is 32-bit words in host byte order."""
    host, port = hex_address.split(":")
    raw = bytes.fromhex(host)
    ip = ipaddress.ip_address(b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4)))
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped
    return ip, int(port, 16)


def _sockets(pid: int, table: str) -> list[tuple[ipaddress.IPv4Address | ipaddress.IPv6Address, int, str]]:
    """(local address, port, state) of the process's own sockets in ``/proc/<pid>/net/<table>``."""
    mine, rows = _socket_inodes(pid), []
    with open(f"/proc/{pid}/net/{table}") as f:
        for line in f.readlines()[1:]:
            fields = line.split()
            if int(fields[9]) in mine:
                rows.append((*_address(fields[1]), fields[3]))
    return rows


def test_a_daemon_with_default_options_listens_on_loopback_only_and_does_not_scout(tmp_path, namespace):
    # Default options but the port: a fixed 7447 could be taken by another run on this machine.
    daemon = DaemonProcess(free_tcp_port(), None, namespace=namespace, log_path=tmp_path / "daemon.log").start()
    try:
        pid = daemon.process.pid
        tcp = _sockets(pid, "tcp") + _sockets(pid, "tcp6")
        udp = _sockets(pid, "udp") + _sockets(pid, "udp6")
    finally:
        daemon.kill()
    listening = [(ip, port) for ip, port, state in tcp if state == TCP_LISTEN]
    assert (ipaddress.ip_address("127.0.0.1"), daemon.port) in listening
    assert all(ip.is_loopback for ip, _ in listening), listening
    assert not [row for row in udp if row[1] == SCOUTING_PORT or not row[0].is_loopback], udp
    assert "WARNING" not in (tmp_path / "daemon.log").read_text()
