# A teacher daemon and a synthetic student on one host.
#   docker compose -f docker/compose.yaml up --build
# The daemon listens inside the compose network only (no ports are published); its state lives
# in the named volume, so `docker compose restart teacher` resumes every curriculum exactly.
name: teachmyagent

services:
  teacher:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: teachmyagent-bus
    command: ["tma", "teacher", "serve", "--listen", "tcp/0.0.0.0:7447", "--state-dir", "/state",
              "--namespace", "tma-compose", "--curriculum", "compose-adr", "--teacher", "adr",
              "--space", "stump_tracks", "--ek", "high", "--seed", "0"]
    volumes:
      - teacher-state:/state
    stop_signal: SIGTERM
    stop_grace_period: 20s

  student:
    image: teachmyagent-bus
    depends_on:
      - teacher
    command: ["python", "-m", "student_service.synthetic_worker", "--connect", "tcp/teacher:7447",
              "--namespace", "tma-compose", "--curriculum", "compose-adr", "--episodes", "3000",
              "--seed", "0"]
    restart: on-failure

volumes:
  teacher-state:
