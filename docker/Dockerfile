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
# EXTRAS: "" for the light daemon/client image, "env,torch,plots" for students and reports
# (compose.yaml builds that one). torch comes from the CPU wheel index unless TORCH_INDEX says otherwise.
ARG EXTRAS=""
ARG TORCH_INDEX=https://download.pytorch.org/whl/cpu
RUN pip install --no-cache-dir --extra-index-url "${TORCH_INDEX}" ".${EXTRAS:+[$EXTRAS]}"

RUN useradd --create-home tma && mkdir /state /runs && chown tma /state /runs
USER tma
VOLUME ["/state", "/runs"]
EXPOSE 7447
CMD ["tma", "teacher", "serve", "--listen", "tcp/0.0.0.0:7447", "--state-dir", "/state"]
