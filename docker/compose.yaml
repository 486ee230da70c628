# The multicam graph, a service per node (docs/docker.md). From the repository root:
#   docker compose -f docker/compose.yaml up --build --abort-on-container-exit sim
# Every node joins the network and IPC namespaces of the idle `net` service, so DDS
# discovery stays on that namespace's localhost (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST)
# and Fast DDS' shared-memory transport works between the containers. Nothing is
# published on the host's network.
#
# Variables: MULTICAM_DOMAIN_ID (42), MULTICAM_ALGORITHM (static; an image policy:
# static, random, c1, c2, c3), MULTICAM_SEED (1000), MULTICAM_FRAMES (1000),
# MULTICAM_MODE (lockstep), MULTICAM_BACKEND (sim), MULTICAM_RUN (compose: the output
# folder under ./runs, whose bag/ must not exist yet).

x-node: &node
  image: multicam:latest
  network_mode: "service:net"
  ipc: "service:net"
  depends_on: [net]
  volumes:
    - ../runs:/runs
  environment: &environment
    ROS_DOMAIN_ID: ${MULTICAM_DOMAIN_ID:-42}
    ROS_AUTOMATIC_DISCOVERY_RANGE: LOCALHOST

services:
  net:
    # Holds the shared network and IPC namespaces; runs no ROS node.
    image: multicam:latest
    build:
      context: ..
      dockerfile: docker/Dockerfile
    ipc: shareable
    shm_size: 2gb  # Docker's default 64 MB /dev/shm is less than one 128 MB DDS segment
    environment: *environment
    command: ["sleep", "infinity"]

  recorder:
    <<: *node
    command: ["ros2", "run", "multicam_metrics", "recorder", "--ros-args",
              "-r", "__node:=recorder",
              "-p", "mode:=${MULTICAM_MODE:-lockstep}",
              "-p", "output:=/runs/${MULTICAM_RUN:-compose}/bag",
              "-p", "linger_s:=1.0",
              "-p", "observation_source:=/multicam/sim_node",
              "-p", "command_source:=/multicam/policy_node"]

  metrics_node:
    <<: *node
    command: ["ros2", "run", "multicam_metrics", "metrics_node", "--ros-args",
              "-r", "__node:=metrics_node",
              "-p", "mode:=${MULTICAM_MODE:-lockstep}",
              "-p", "frames:=${MULTICAM_FRAMES:-1000}",
              "-p", "summary_path:=/runs/${MULTICAM_RUN:-compose}/metrics.json",
              "-p", "exit_when_done:=true", "-p", "wait_for_subscribers:=1",
              "-p", "observation_source:=/multicam/sim_node"]

  magnet_driver_1:
    <<: *node
    command: ["ros2", "run", "multicam_sim", "magnet_driver_node", "--ros-args",
              "-r", "__node:=magnet_driver_1",
              "-p", "camera_id:=1", "-p", "autostart:=false",
              "-p", "mode:=${MULTICAM_MODE:-lockstep}",
              "-p", "backend:=${MULTICAM_BACKEND:-sim}",
              "-p", "wait_for_subscribers:=4",
              "-p", "command_source:=/multicam/policy_node"]

  magnet_driver_2:
    <<: *node
    command: ["ros2", "run", "multicam_sim", "magnet_driver_node", "--ros-args",
              "-r", "__node:=magnet_driver_2",
              "-p", "camera_id:=2", "-p", "autostart:=false",
              "-p", "mode:=${MULTICAM_MODE:-lockstep}",
              "-p", "backend:=${MULTICAM_BACKEND:-sim}",
              "-p", "wait_for_subscribers:=4",
              "-p", "command_source:=/multicam/policy_node"]

  magnet_driver_3:
    <<: *node
    command: ["ros2", "run", "multicam_sim", "magnet_driver_node", "--ros-args",
              "-r", "__node:=magnet_driver_3",
              "-p", "camera_id:=3", "-p", "autostart:=false",
              "-p", "mode:=${MULTICAM_MODE:-lockstep}",
              "-p", "backend:=${MULTICAM_BACKEND:-sim}",
              "-p", "wait_for_subscribers:=4",
              "-p", "command_source:=/multicam/policy_node"]

  lifecycle_manager:
    <<: *node
    # Takes the three drivers (started unconfigured) through configure, then activate.
    depends_on: [net, magnet_driver_1, magnet_driver_2, magnet_driver_3]
    command: ["ros2", "run", "multicam_sim", "lifecycle_manager", "--ros-args",
              "-r", "__node:=lifecycle_manager",
              "-p", "node_names:=['/multicam/magnet_driver_1', '/multicam/magnet_driver_2',
                    '/multicam/magnet_driver_3']"]

  policy_node:
    <<: *node
    command: ["ros2", "run", "multicam_policy", "policy_node", "--ros-args",
              "-r", "__node:=policy_node",
              "-p", "mode:=${MULTICAM_MODE:-lockstep}",
              "-p", "algorithm:=${MULTICAM_ALGORITHM:-static}",
              "-p", "seed:=${MULTICAM_SEED:-1000}",
              "-p", "wait_for_subscribers:=4",
              "-p", "observation_source:=/multicam/sim_node"]

  sim:
    <<: *node
    # Started last; frame 0 waits until every reader of an image policy's graph has
    # matched: the recorder (all seven), the metrics node (cloud, poses), the policy (image),
    # and every driver is ready (activated by the lifecycle manager, its position topic
    # heard by the sim, its peers and the recorder: wait_for_subscribers 4; the policy
    # likewise waits for its wait_for_subscribers).
    depends_on: [net, recorder, metrics_node, magnet_driver_1, magnet_driver_2,
                 magnet_driver_3, lifecycle_manager, policy_node]
    command: ["ros2", "run", "multicam_sim", "sim_node", "--ros-args",
              "-r", "__node:=sim_node",
              "-p", "mode:=${MULTICAM_MODE:-lockstep}",
              "-p", "algorithm:=${MULTICAM_ALGORITHM:-static}",
              "-p", "seed:=${MULTICAM_SEED:-1000}",
              "-p", "frames:=${MULTICAM_FRAMES:-1000}",
              "-p", "stats_path:=/runs/${MULTICAM_RUN:-compose}/sim_stats.json",
              "-p", "wait_for_subscribers:=['tissue/points=2', 'cameras/poses=2',
                    'state/image=2', 'tool/pose=1', 'reward=1', '/clock=1', 'health=1']"]
