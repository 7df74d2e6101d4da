# The full mada stack: a Zenoh router and the four services, one image for all of them.
#   docker compose up                      # simulated mission; recordings in ./recordings/<mission_id>/
#   MADA_MAP=large MADA_SEED=3 docker compose up
# Each service writes recordings/<mission_id>/<service>.rrd; `rerun recordings/<id>/*.rrd` merges them.
# A real ROS 2 robot (zenoh-bridge-ros2dds connected to the router; see docs/hardware.md), without
# the simulator:
#   MADA_REALTIME=1 docker compose --profile hardware up router perception planner follower bridge
name: mada

x-service: &service
  build: .
  image: mada:0.1.0
  depends_on:
    router:
      condition: service_started
  environment: &env
    MADA_ROBOT: ${MADA_ROBOT:-robot}
    MADA_CONNECT: tcp/router:7447
    MADA_ZENOH_MODE: peer
    MADA_RECORDINGS: /recordings
    MADA_REALTIME: ${MADA_REALTIME:-}
  volumes:
    - ./recordings:/recordings
  restart: on-failure
  healthcheck: &health
    test: ["CMD", "python", "-m", "services.health", "--timeout", "3", "planner"]
    interval: 10s
    timeout: 8s
    retries: 3
    start_period: 30s

services:
  router:
    image: eclipse/zenoh:1.10.2
    command: ["--config", "/config/router.json5"]
    volumes:
      - ./config:/config:ro
    ports:
      - "7447:7447"

  perception:
    <<: *service
    command: ["mada-perception"]
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.health", "--timeout", "3", "perception"]

  planner:
    <<: *service
    command: ["mada-planner"]
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.health", "--timeout", "3", "planner"]

  follower:
    <<: *service
    command: ["mada-follower"]
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.health", "--timeout", "3", "follower"]

  simulator:
    <<: *service
    restart: "no"
    command:
      - mada-simulator
      - --map
      - ${MADA_MAP:-small}
      - --obstacles
      - ${MADA_OBSTACLES:-10}
      - --obstacle-speed
      - ${MADA_OBSTACLE_SPEED:-slow}
      - --seed
      - ${MADA_SEED:-0}
      - --strategy
      - ${MADA_STRATEGY:-mada}
      - --out
      - /out
    volumes:
      - ./recordings:/recordings
      - ./out/compose:/out
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.health", "--timeout", "3", "simulator"]

  bridge:
    <<: *service
    profiles: ["hardware"]
    restart: "no"
    environment:
      <<: *env
      MADA_REALTIME: "1"
    command:
      - mada-bridge
      - --map
      - ${MADA_ROBOT_MAP:-topic}
      - --ros-prefix
      - ${MADA_ROS_PREFIX:-/}
      - --pose-source
      - ${MADA_POSE_SOURCE:-odom}
      - --distro
      - ${MADA_ROS_DISTRO:-humble}
      - --laser-x
      - ${MADA_LASER_X:-0.0}
      - --laser-y
      - ${MADA_LASER_Y:-0.0}
      - --laser-yaw
      - ${MADA_LASER_YAW:-0.0}
      - --visibility
      - ${MADA_VISIBILITY:-5.0}
      - --strategy
      - ${MADA_STRATEGY:-mada}
      - --out
      - /out
    volumes:
      - ./recordings:/recordings
      - ./out/hardware:/out
      - ./maps:/maps:ro
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.health", "--timeout", "3", "bridge"]
