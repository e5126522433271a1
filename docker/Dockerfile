# One image for every part of a compose fleet: the Zenoh router, the recorder and the robots
# (see sim/docker/compose.py).  pathsync and its dependencies come in as wheels built on the host
# (bash docker/wheels.sh writes them into docker/wheels/), so the build needs no network.
#
#   docker build --network none -t pathsync:local docker                  # on python:3.11-slim
#   docker build --network none --build-arg BASE_IMAGE=pathsync-base:local -t pathsync:local docker
#
# The base needs a Python matching the wheels (3.11 by default) with its venv module: the official
# python:3.11-slim, or Debian bookworm's python3 and python3-venv (docker/e2e.sh builds such a
# base with debootstrap).
ARG BASE_IMAGE=python:3.11-slim
FROM ${BASE_IMAGE}
COPY wheels/ /tmp/wheels/
RUN python3 -m venv /opt/pathsync \
    && /opt/pathsync/bin/python -m pip install --no-index --no-cache-dir --disable-pip-version-check -q \
       --find-links /tmp/wheels pathsync \
    && rm -rf /tmp/wheels \
    && /opt/pathsync/bin/pathsync --help > /dev/null
ENV PATH=/opt/pathsync/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    MPLCONFIGDIR=/tmp/matplotlib
WORKDIR /pathsync
CMD ["pathsync", "--help"]
