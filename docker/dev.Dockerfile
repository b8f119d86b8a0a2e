# Development and sim machine (amd64): Debian 12, Python 3.11, ROS 2 Jazzy from the ros-jazzy-*
# pip wheels in /ufo/.venv, set up by scripts/setup.sh exactly as on a bare host. It runs the
# demo, the tests and every node but the hardware ones (imu_driver needs the Pi's buses). From
# the repository root:
#   docker build -f docker/dev.Dockerfile -t ufo-dev .
#   docker run --rm -v "$PWD/runs:/ufo/runs" ufo-dev                       # the demo, platform A
#   docker run --rm -v "$PWD/runs:/ufo/runs" ufo-dev ./scripts/demo.sh --platform C
#   docker run --rm ufo-dev ./scripts/test.sh                               # every test
#   docker run --rm -it ufo-dev bash                                        # a shell: . scripts/env.sh
FROM --platform=linux/amd64 python:3.11-slim-bookworm
# build-essential and cmake: ufo_msgs (ament_cmake) and spidev's C extension.
RUN apt-get update \
 && apt-get install -y --no-install-recommends build-essential cmake git \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /ufo
COPY requirements.txt requirements-build.txt pytest.ini conftest.py ruff.toml ./
COPY scripts ./scripts
COPY tests ./tests
COPY ufo_ws/src ./ufo_ws/src
RUN UFO_PYTHON=python3.11 ./scripts/setup.sh
CMD ["./scripts/demo.sh"]
