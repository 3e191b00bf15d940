# The robot image: robot-dashboard and robot_agent on ROS 2 Jazzy.
#   make vendor && docker build -t robot-dashboard .
#   docker run --network host -v rd-data:/data -e ROBOT=$(hostname) robot-dashboard
# The dashboard runs on gunicorn (docs/deploy.md); its settings can be given as DASHBOARD_SERVER_*
# variables (-e DASHBOARD_SERVER_THREADS=1024). `docker stop` (SIGTERM) stops the robot first.
# BASE defaults to the official Jazzy image (rclpy from apt). For a base without ROS (tests,
# a laptop), pass --build-arg ROS_FROM=pip to take rclpy from PyPI's Jazzy wheels instead.
ARG BASE=ros:jazzy
FROM ${BASE}
ARG ROS_FROM=apt

ENV DEBIAN_FRONTEND=noninteractive PIP_DISABLE_PIP_VERSION_CHECK=1 PYTHONDONTWRITEBYTECODE=1
# build-essential and python3-dev compile duckietown_msgs' typesupport (below), then go again
RUN apt-get update \
 && apt-get install -y --no-install-recommends python3 python3-venv python3-pip ca-certificates \
        build-essential python3-dev \
 && if [ "$ROS_FROM" = apt ]; then apt-get install -y --no-install-recommends \
        python3-rclpy ros-jazzy-std-msgs ros-jazzy-sensor-msgs ros-jazzy-geometry-msgs \
        ros-jazzy-rmw-fastrtps-cpp ros-jazzy-rosidl-default-generators; fi \
 && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/robot-dashboard
COPY pyproject.toml README.md ./
COPY dashboard ./dashboard
COPY robot_agent ./robot_agent
COPY robot_link ./robot_link
COPY packages ./packages
COPY templates ./templates
COPY static ./static
COPY scripts/run-dev.sh ./scripts/run-dev.sh
# static/vendor comes from `make vendor` (npm) on the build machine: never committed, required here
RUN test -f static/vendor/socket.io.min.js || { echo "run 'make vendor' before docker build" >&2; exit 1; }
RUN python3 -m venv --system-site-packages /opt/venv \
 && /opt/venv/bin/pip install --no-cache-dir . \
 && if [ "$ROS_FROM" = pip ]; then /opt/venv/bin/pip install --no-cache-dir ".[ros]"; fi
# duckietown_msgs (no package exists): typesupport built from robot_agent/ros_types, installed
# beside std_msgs (/opt/ros/jazzy or the venv), and checked importable
RUN bash -c 'if [ -f /opt/ros/jazzy/setup.bash ]; then source /opt/ros/jazzy/setup.bash; fi \
 && /opt/venv/bin/python -m robot_agent.ros_types.build \
 && /opt/venv/bin/python -c "from duckietown_msgs.msg import Twist2DStamped, WheelsCmdStamped, BoolStamped"' \
 && apt-get purge -y --auto-remove build-essential python3-dev

RUN useradd --create-home --uid 1000 robot && mkdir -p /data && chown robot /data
USER robot
VOLUME /data
ENV BIN=/opt/venv/bin DATA_DIR=/data HOST=127.0.0.1 PORT=8000 ROBOT=duckiebot BACKEND=ros \
    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s \
  CMD /opt/venv/bin/python -c "import os,urllib.request; urllib.request.urlopen(f'http://127.0.0.1:{os.environ[\"PORT\"]}/healthz', timeout=4)"
CMD ["/bin/bash", "-c", "if [ -f /opt/ros/jazzy/setup.bash ]; then source /opt/ros/jazzy/setup.bash; fi; exec scripts/run-dev.sh"]
