# The flight stack on a Raspberry Pi 4 or 5 with a 64-bit OS (arm64): imu_driver, imu_aggregator,
# calibration, controller and mavlink_bridge (ufo_bringup/launch/hardware.launch.xml), on the
# official ROS 2 Jazzy image (Ubuntu 24.04). From the repository root, on the Pi:
#   docker build -f docker/pi.Dockerfile -t ufo-pi .
# or on a PC with buildx and QEMU:
#   docker buildx build --platform linux/arm64 -f docker/pi.Dockerfile -t ufo-pi --load .
# Run (docs/hardware.md): host networking for DDS, the IMU bus and the Pixfalcon's serial port;
# calibrations are written to /ufo/data:
#   docker run --rm -it --network host --ipc host -e ROS_DOMAIN_ID=0 \
#     --device /dev/i2c-1 --device /dev/serial0 -v "$HOME/ufo-data:/ufo/data" ufo-pi
#   SPI instead of I2C: --device /dev/spidev0.0 --device /dev/spidev0.1 ... and append
#     ros2 launch ufo_bringup hardware.launch.xml imu_bus:=spi
FROM --platform=linux/arm64 ros:jazzy-ros-base
SHELL ["/bin/bash", "-o", "pipefail", "-c"]
# numpy, scipy and lxml from Ubuntu: ROS's message modules are built against its numpy.
# build-essential and python3-dev: spidev compiles a C extension. i2c-tools: i2cdetect on the Pi.
RUN apt-get update \
 && apt-get install -y --no-install-recommends \
      build-essential python3-dev python3-pip python3-colcon-common-extensions \
      python3-numpy python3-scipy python3-yaml python3-lxml i2c-tools \
 && rm -rf /var/lib/apt/lists/*
# The hardware and MAVLink libraries, and HiGHS for the controller's allocation, at the pins of
# requirements.txt (pyserial: pymavlink's serial link to the Pixfalcon; highspy has arm64
# wheels for glibc >= 2.28, and any numpy: Ubuntu's satisfies it).
RUN pip3 install --no-cache-dir --break-system-packages \
      smbus2==0.6.1 spidev==3.8 pymavlink==2.4.50 pyserial==3.5 highspy==1.16.0
WORKDIR /ufo
# The sim (ufo_sim, PyBullet) stays off the vehicle.
COPY ufo_ws/src/ufo_msgs ufo_ws/src/ufo_msgs
COPY ufo_ws/src/ufo_common ufo_ws/src/ufo_common
COPY ufo_ws/src/ufo_estimation ufo_ws/src/ufo_estimation
COPY ufo_ws/src/ufo_control ufo_ws/src/ufo_control
COPY ufo_ws/src/ufo_hardware ufo_ws/src/ufo_hardware
COPY ufo_ws/src/ufo_bringup ufo_ws/src/ufo_bringup
RUN source /opt/ros/jazzy/setup.bash \
 && cd ufo_ws \
 && colcon build --packages-up-to ufo_bringup --event-handlers console_direct- \
 && rm -rf build log
WORKDIR /ufo/data
ENTRYPOINT ["/bin/bash", "-c", "source /opt/ros/jazzy/setup.bash && source /ufo/ufo_ws/install/setup.bash && exec \"$@\"", "--"]
CMD ["ros2", "launch", "ufo_bringup", "hardware.launch.xml"]
