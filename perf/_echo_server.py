"""A raw zenoh queryable that replies every request's payload unchanged (baseline for teacher_rtt).

    python -m perf._echo_server --listen tcp/127.0.0.1:PORT --namespace NS --key 'perfecho/v1/teacher/*/sample'

The session is built exactly like the teacher daemon's (``SessionOptions(listen=..., namespace=...)``,
peer mode, no multicast scouting) and the queryable is a callback queryable like the daemon's, so
the only difference from a daemon round trip is the work the daemon does in Python.  Prints
``echo server ready`` once the queryable is declared; exits cleanly on SIGTERM/SIGINT or when its
stdin is closed.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

import zenoh

from protocol.session import SessionOptions, add_zenoh_config_argument, open_session


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--listen", required=True, help="zenoh endpoint to listen on")
    parser.add_argument("--namespace", default=None)
    parser.add_argument("--key", default="perfecho/v1/teacher/*/sample", help="key expression to serve")
    add_zenoh_config_argument(parser)
    args = parser.parse_args(argv)

    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())

    def watch_stdin() -> None:
        try:
            while sys.stdin.buffer.read(1024):
                pass
        except (OSError, ValueError):
            pass
        stop.set()

    def on_query(query: zenoh.Query) -> None:
        payload = query.payload.to_bytes() if query.payload is not None else b""
        query.reply(query.key_expr, payload)

    options = SessionOptions(listen=[args.listen], namespace=args.namespace, config_file=args.zenoh_config)
    session = open_session(options)
    try:
        queryable = session.declare_queryable(args.key, on_query)
        try:
            threading.Thread(target=watch_stdin, name="stdin-watch", daemon=True).start()
            print("echo server ready", flush=True)
            while not stop.wait(0.5):
                pass
        finally:
            queryable.undeclare()
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
