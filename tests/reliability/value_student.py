"""A student process that only serves its value estimator, for the fuzz tests of the value endpoint.

Usage: python value_student.py LISTEN_ENDPOINT NAMESPACE CLIENT_ID
A ``TeacherClient`` with client id CLIENT_ID serves ``<root>/v1/student/<CLIENT_ID>/value`` on a
session listening on LISTEN_ENDPOINT (no daemon is needed to serve).  The estimator answers the
sum of each task's parameters plus the length of its initial observation (or -1 without one), and
counts its calls.  Prints ``value student ready``; then on stdin ``calls`` prints that count and
``exit`` (or end of input) stops.
"""

import sys
import threading

import numpy as np

from protocol import SessionOptions, TeacherClient


def main() -> int:
    endpoint, namespace, client_id = sys.argv[1:4]
    calls = 0
    lock = threading.Lock()

    def estimate(tasks: np.ndarray, obs: list) -> list[float]:
        nonlocal calls
        with lock:
            calls += 1
        return [float(t.sum()) + (len(o) if o is not None else -1) for t, o in zip(tasks, obs)]

    options = SessionOptions(listen=[endpoint], namespace=namespace)
    with TeacherClient("unused", session_options=options, client_id=client_id) as client:
        client.serve_value_estimator(estimate)
        print("value student ready", flush=True)
        for line in sys.stdin:
            if line.strip() == "calls":
                with lock:
                    print(calls, flush=True)
            elif line.strip() == "exit":
                break
    return 0


if __name__ == "__main__":
    sys.exit(main())
