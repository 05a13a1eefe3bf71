# The local stand-in for python:3.11-slim that `make test-docker` (docker/smoke.py) builds where no
# image registry can be reached: Debian bookworm's python3 (3.11) in a venv at /opt/venv, first on
# PATH, so that `pip install` and `tma` in docker/Dockerfile work as in the official image.
#   ROOTFS: the image docker/smoke.py imported from a debootstrapped minbase rootfs.
# The build context (written by docker/smoke.py) holds the host's pip settings, translated:
#   pip.conf         index / find-links / constraint / cert settings of the host's pip, local
#                    package directories rewritten to the loopback server that smoke.py runs
#   constraints.txt  the host's pip constraints (may be empty)
#   ca-certificates.crt  the host's CA bundle (HTTPS to the package registries goes through it)
ARG ROOTFS=tma-bookworm:minbase
FROM ${ROOTFS}

ENV DEBIAN_FRONTEND=noninteractive \
    LANG=C.UTF-8

RUN apt-get update \
    && apt-get install -y --no-install-recommends python3 python3-venv \
    && rm -rf /var/lib/apt/lists/* /var/cache/apt/*.bin /usr/share/doc/* /usr/share/man/*

COPY ca-certificates.crt /etc/ssl/certs/ca-certificates.crt
COPY constraints.txt /etc/pip/constraints.txt
COPY pip.conf /etc/pip.conf

RUN python3 -m venv /opt/venv && /opt/venv/bin/python -m pip --version

ENV PATH=/opt/venv/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
    SSL_CERT_FILE=/etc/ssl/certs/ca-certificates.crt

CMD ["python3"]
