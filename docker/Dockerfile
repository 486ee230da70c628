# multicam on ROS 2 Jazzy (docs/docker.md). Build from the repository root:
#   docker build -f docker/Dockerfile -t multicam .
# ROS 2 (rclpy, the messages, ros2 bag with MCAP) comes from apt on the image's Python
# 3.12; the project's pinned Python set (requirements-core.txt, the same file .venv
# installs) goes into a venv that also sees the apt ROS packages.
#
# torch: requirements-core.txt pins the version; which build pip fetches depends on the
# package index. To get the CPU build, pass the index that serves it as a build argument:
#   docker build --build-arg TORCH_INDEX_URL=<a PyTorch CPU wheel index> ...
FROM ros:jazzy

ARG TORCH_INDEX_URL=""

SHELL ["/bin/bash", "-o", "pipefail", "-c"]

# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends \
        python3-venv \
        python3-pip \
        ros-jazzy-rosbag2-storage-mcap \
        ros-jazzy-diagnostic-msgs \
    && rm -rf /var/lib/apt/lists/*

ENV MULTICAM_HOME=/opt/multicam \
    VIRTUAL_ENV=/opt/multicam/venv \
    PATH=/opt/multicam/venv/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST \
    ROS_DOMAIN_ID=42

WORKDIR /opt/multicam

COPY requirements-core.txt ./
RUN python3 -m venv --system-site-packages "$VIRTUAL_ENV" \
    && pip install --no-cache-dir ${TORCH_INDEX_URL:+--extra-index-url "$TORCH_INDEX_URL"} \
        -r requirements-core.txt

COPY src/ src/
# colcon (from the pinned set) builds every package into ros2_ws/install, so `ros2 run`
# and `ros2 launch` find them; the venv gets them too, for the `multicam` CLI.
WORKDIR /opt/multicam/ros2_ws
RUN . /opt/ros/jazzy/setup.sh \
    && colcon --log-level error build --base-paths ../src \
    && pip install --no-cache-dir --no-deps --no-build-isolation \
        ../src/multicam_common ../src/multicam_sim ../src/multicam_policy ../src/multicam_metrics ../src/multicam_bringup

COPY docker/entrypoint.sh /opt/multicam/entrypoint.sh
RUN useradd --uid 10001 --create-home --shell /bin/bash multicam \
    && mkdir -p /runs \
    && chown 10001:10001 /runs
USER 10001:10001
WORKDIR /runs
VOLUME ["/runs"]

ENTRYPOINT ["/opt/multicam/entrypoint.sh"]
CMD ["multicam", "run", "--algorithm", "static", "--seed", "1000", "--frames", "1000", "--out", "/runs/default"]
