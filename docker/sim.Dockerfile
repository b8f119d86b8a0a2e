# Development and sim machine: the same set-up as a bare Debian 12 host (ROS 2 Jazzy from the
# ros-jazzy-* pip wheels into /ufo/.venv). Build from the repository root:
#   docker build -f docker/sim.Dockerfile -t ufo-sim .
#   docker run --rm -v "$PWD/runs:/ufo/runs" ufo-sim ./scripts/demo.sh --platform C
FROM python:3.11-slim-bookworm
RUN apt-get update \
 && apt-get install -y --no-install-recommends build-essential cmake git \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /ufo
COPY requirements.txt requirements-build.txt ./
COPY scripts ./scripts
COPY ufo_ws/src ./ufo_ws/src
RUN UFO_PYTHON=python3.11 ./scripts/setup.sh
CMD ["./scripts/demo.sh"]
