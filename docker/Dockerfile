# The image of the project's services; the command picks the role (default: the teacher daemon).
#   docker build -f docker/Dockerfile --build-arg EXTRAS=env,torch,plots -t teachmyagent-bus .   # full
#   docker build -f docker/Dockerfile -t teachmyagent-bus:light .   # daemon of non-neural teachers, clients
#   docker run --rm teachmyagent-bus tma teacher list
# HEALTHCHECK asks the daemon of this container for its info over the bus (`tma teacher info`);
# containers that run another role disable it (docker/compose.yaml) or override it.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    OMP_NUM_THREADS=1 \
    OPENBLAS_NUM_THREADS=1

WORKDIR /app
COPY pyproject.toml README.md ./
COPY protocol ./protocol
COPY teacher_service ./teacher_service
COPY env_service ./env_service
COPY student_service ./student_service
COPY benchmark ./benchmark
COPY perf ./perf
COPY tma ./tma
COPY dashboard ./dashboard
# EXTRAS: "" for the light image (a daemon of the non-neural teachers, clients, the healthcheck);
# "env,torch,plots" for students, reports and a daemon that hosts goal_gan, setter_solver or spdl
# (compose.yaml builds that one). torch comes from the CPU wheel index unless TORCH_INDEX says otherwise.
ARG EXTRAS=""
ARG TORCH_INDEX=https://download.pytorch.org/whl/cpu
RUN pip install --no-cache-dir --extra-index-url "${TORCH_INDEX}" ".${EXTRAS:+[$EXTRAS]}"

RUN useradd --create-home tma && mkdir /state /runs && chown tma /state /runs
USER tma
VOLUME ["/state", "/runs"]
EXPOSE 7447
HEALTHCHECK --interval=15s --timeout=30s --start-period=60s --retries=3 \
    CMD ["tma", "teacher", "info", "--connect", "tcp/127.0.0.1:7447", "--timeout", "10"]
CMD ["tma", "teacher", "serve", "--listen", "tcp/0.0.0.0:7447", "--state-dir", "/state"]
