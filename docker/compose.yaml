# The benchmark on one host: a teacher daemon and N student workers sharing one run directory.
#   EXPERIMENT=stump_tracks PROFILE=quick docker compose -f docker/compose.yaml up --build --scale student=4
#   docker compose -f docker/compose.yaml run --rm report      # tma bench report on the results
# Each student replica runs `tma bench worker`: it takes the seeds nobody holds (a claim file per
# seed), one after another, and stays while other replicas hold seeds, taking over those of a
# replica that died, until every seed is done; `docker compose up` again resumes interrupted seeds
# from their checkpoints and never reruns a finished one. The daemon listens inside the compose
# network only; its state and every seed's logs live in the named volume `bench-runs`.
# The daemon keeps the full image (EXTRAS env,torch,plots): the experiments' goal_gan, setter_solver
# and spdl teachers run in it. Its healthcheck asks it for its info over the bus; the students start
# once it is healthy, and the other services carry no healthcheck. `make test-docker` runs this file
# on a real engine (docker/smoke.py).
name: teachmyagent

x-image: &image
  image: teachmyagent-bus
  volumes:
    - bench-runs:/runs

services:
  teacher:
    <<: *image
    build:
      context: ..
      dockerfile: docker/Dockerfile
      args:
        EXTRAS: "env,torch,plots"
    command: ["tma", "teacher", "serve", "--listen", "tcp/0.0.0.0:7447", "--state-dir", "/runs/bench/daemon",
              "--namespace", "tma-compose"]
    stop_signal: SIGTERM
    stop_grace_period: 20s
    healthcheck:
      test: ["CMD", "tma", "teacher", "info", "--connect", "tcp/127.0.0.1:7447", "--namespace", "tma-compose",
             "--timeout", "10"]
      interval: 15s
      timeout: 30s
      start_period: 60s
      retries: 3

  student:
    <<: *image
    depends_on:
      teacher:
        condition: service_healthy
    healthcheck:
      disable: true
    command: ["tma", "bench", "worker", "--run-dir", "/runs/bench", "--connect", "tcp/teacher:7447",
              "--namespace", "tma-compose", "--profile", "${PROFILE:-quick}", "${EXPERIMENT:-stump_tracks}"]
    stop_signal: SIGTERM        # the worker's student checkpoints, then exits
    stop_grace_period: 60s
    restart: on-failure

  report:
    <<: *image
    profiles: ["report"]
    healthcheck:
      disable: true
    command: ["tma", "bench", "report", "/runs/bench", "--out", "/runs/bench/report"]

volumes:
  bench-runs:
