# One image for every service of the project; the command picks the role.
#   docker build -f docker/Dockerfile -t teachmyagent-bus .
#   docker run --rm teachmyagent-bus tma teacher list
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
# EXTRAS: "" for the light daemon/client image, "env" to add the pymunk environments.
ARG EXTRAS=""
RUN pip install --no-cache-dir ".${EXTRAS:+[$EXTRAS]}"

RUN useradd --create-home tma && mkdir /state && chown tma /state
USER tma
VOLUME ["/state"]
EXPOSE 7447
CMD ["tma", "teacher", "serve", "--listen", "tcp/0.0.0.0:7447", "--state-dir", "/state"]
