# The full mada stack: a Zenoh router and the four services, one image for all of them.
#   docker compose up                      # simulated mission; recordings in ./recordings/<mission_id>/
#   MADA_MAP=large MADA_SEED=3 docker compose up
# Each service writes recordings/<mission_id>/<service>.rrd; `rerun recordings/<id>/*.rrd` merges them.
# A real ROS 2 robot (zenoh-bridge-ros2dds connected to the router; see docs/hardware.md), without
# the simulator:
#   MADA_REALTIME=1 docker compose --profile hardware up router perception planner follower bridge
# The router authenticates every session (user/password) and enforces config/router-acl.json5; the
# credentials are docker secrets in ./secrets/ (not committed; config/README.md says how to make them).
# Crash and restart: every service keeps its state in ./out/state/<mission_id>/ and docker restarts a
# crashed one, which resumes where it stopped. The mission id is fixed (MADA_MISSION_ID, default
# compose-1) so that a restarted simulator finds its state: give each new mission a new id, e.g.
#   MADA_MISSION_ID=run-2 docker compose up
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
    MADA_ZENOH_MODE: client  # all traffic through the router, where the access control applies
    MADA_ZENOH_CONFIG: /run/secrets/zenoh_client.json5  # this service's zenoh user and password
    MADA_RECORDINGS: /recordings
    MADA_REALTIME: ${MADA_REALTIME:-0}
    MADA_STATE_DIR: /state  # step log + snapshots: a service restarted after a crash resumes
  volumes:
    - ./recordings:/recordings
    - ./out/state:/state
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
    command: ["--config", "/config/router-acl.json5"]
    volumes:
      - ./config:/config:ro
    secrets:
      - zenoh_users  # /run/secrets/zenoh_users: the user:password dictionary
    ports:
      - "7447:7447"

  perception:
    <<: *service
    command: ["mada-perception"]
    secrets:
      - source: zenoh_perception
        target: zenoh_client.json5
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.health", "--timeout", "3", "perception"]

  planner:
    <<: *service
    command: ["mada-planner"]
    secrets:
      - source: zenoh_planner
        target: zenoh_client.json5
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.health", "--timeout", "3", "planner"]

  follower:
    <<: *service
    command: ["mada-follower"]
    secrets:
      - source: zenoh_follower
        target: zenoh_client.json5
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.health", "--timeout", "3", "follower"]

  simulator:
    <<: *service
    restart: on-failure  # a crashed simulator resumes the same mission from /state
    secrets:
      - source: zenoh_simulator
        target: zenoh_client.json5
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
      - --mission-id
      - ${MADA_MISSION_ID:-compose-1}  # a restart needs the same id; use a new one per mission
      - --out
      - /out
    volumes:
      - ./recordings:/recordings
      - ./out/state:/state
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
    secrets:
      - source: zenoh_bridge
        target: zenoh_client.json5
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

# Zenoh credentials (never committed): see config/README.md.
secrets:
  zenoh_users:
    file: ./secrets/zenoh_users.txt
  zenoh_simulator:
    file: ./secrets/simulator.json5
  zenoh_bridge:
    file: ./secrets/bridge.json5
  zenoh_perception:
    file: ./secrets/perception.json5
  zenoh_planner:
    file: ./secrets/planner.json5
  zenoh_follower:
    file: ./secrets/follower.json5
