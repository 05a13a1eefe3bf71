"""A client process for the crash tests: runs episodes against a curriculum, records what it reported.

Usage: python episode_client.py ENDPOINT NAMESPACE CURRICULUM EPISODES OUT_JSON [BATCH [MODE]]
(MODE: the zenoh mode, e.g. client to reach the daemon only through a router; default peer.)
The return of an episode is a fixed function of the task, so the run is reproducible given the
order of events the daemon applied.
"""

import json
import sys
import time

from protocol import SessionOptions, TeacherClient


def episode_return(params) -> float:
    return 250.0 if params[0] < 1.0 else -50.0


def main() -> int:
    endpoint, namespace, curriculum, episodes, out = sys.argv[1:6]
    batch = int(sys.argv[6]) if len(sys.argv) > 6 else 1
    mode = sys.argv[7] if len(sys.argv) > 7 else None
    reported = []
    options = SessionOptions(connect=[endpoint], namespace=namespace, mode=mode)
    with TeacherClient(curriculum, session_options=options, retry_deadline=60.0,
                       request_timeout=1.0, report_batch_size=batch) as client:
        client.wait_until_ready(30)
        for _ in range(int(episodes)):
            task = client.sample_task()
            client.report_episode(task, episode_return(task.params), length=10)
            reported.append(task.id)
            time.sleep(0.001)
        client.flush()
    with open(out, "w") as f:
        json.dump({"reported": reported, "client": client.client_id}, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
