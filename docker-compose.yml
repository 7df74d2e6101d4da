# The full mada stack: a Zenoh router and the four services, one image for all of them.
#   make secrets                                     # once: the router's users and each service's credentials
#   docker compose up --exit-code-from simulator     # one simulated mission; the stack stops with it
#   MADA_MAP=large MADA_SEED=3 MADA_MAX_TIME=120 docker compose up --exit-code-from simulator
#   MADA_VIEWER=rerun+http://host.docker.internal:9876/proxy docker compose up ...   # live, to `rerun` here
# Outputs: ./out/compose/summary.json (+ trajectory.csv), ./recordings/<mission_id>/<service>.rrd
# (`rerun recordings/<id>/*.rrd` merges them), owned by the host user who ran `make secrets`.
#
# Missions: every `docker compose up` runs a NEW mission. Docker restarts a crashed service
# (restart: on-failure), which resumes its mission from ./out/state/<mission_id>/; a simulator
# killed mid-mission is resumed by its restart as well (./out/state/current-mission.json says the
# mission is still running). To resume a mission stopped with Ctrl-C: MADA_RESUME=1 docker compose up;
# to run or resume a given one: MADA_MISSION_ID=<id> docker compose up.
# Without --exit-code-from the four services still stop at the end of the mission; only the router
# stays up (Ctrl-C or `docker compose down`).
#
# Who owns what: the services start as root only in their entrypoint (services/runtime/container.py), which
# runs the command as the uid:gid owning the mounted secret, i.e. the host user who ran
# `make secrets` (any uid, root included), and hands the bind-mounted output folders to that user.
# Secrets stay 0600 on the host; outputs are the host user's.
#
# A real ROS 2 robot (zenoh-bridge-ros2dds connected to this router; docs/hardware.md): the bridge
# replaces the simulator and brings up the real-time planning services it depends on:
#   docker compose --profile hardware up bridge
# The router authenticates every session (user/password) and enforces config/router-acl.json5; the
# credentials are docker secrets in ./secrets/ (not committed; `make secrets`, config/README.md).
name: mada

x-service: &service
  build:
    context: .
    args:
      BASE_IMAGE: ${MADA_BASE_IMAGE:-python:3.11-slim}
  image: mada:0.1.0
  depends_on:
    router:
      condition: service_healthy
  environment: &env
    MADA_ROBOT: ${MADA_ROBOT:-robot}
    MADA_CONNECT: tcp/router:7447
    MADA_ZENOH_MODE: client  # all traffic through the router, where the access control applies
    MADA_ZENOH_CONFIG: /run/secrets/zenoh_client.json5  # this service's zenoh user and password
    MADA_RECORDINGS: /recordings
    MADA_REALTIME: ${MADA_REALTIME:-0}
    MADA_STATE_DIR: /state  # step log + snapshots: a service restarted after a crash resumes
    MADA_WRITABLE: /recordings:/state  # folders the entrypoint gives to the host user
    MADA_HEARTBEAT: /tmp/mada-heartbeat  # rewritten every 2 s while announced and connected
    MADA_STATE_KEY_FILE: /run/secrets/state.key  # signs the snapshots; outside /state, kept across ups
    # a live view: empty = recordings in ./recordings; rerun+http://host.docker.internal:9876/proxy =
    # stream to a Rerun viewer on this host (`rerun` there listens on 0.0.0.0:9876), no .rrd files
    MADA_VIEWER: ${MADA_VIEWER:-}
  extra_hosts:
    - "host.docker.internal:host-gateway"  # the host, from a container (Linux; Docker Desktop has it)
  volumes:
    - ./recordings:/recordings
    - ./out/state:/state
  restart: on-failure
  healthcheck: &health
    # reads the heartbeat file (no zenoh session per probe)
    test: ["CMD", "python", "-m", "services.runtime.health", "--heartbeat", "/tmp/mada-heartbeat", "--max-age", "10",
           "planner"]
    interval: 15s
    timeout: 5s
    retries: 3
    start_period: 60s

x-realtime: &realtime
  <<: *service
  profiles: ["hardware"]
  environment:
    <<: *env
    MADA_REALTIME: "1"  # a real robot: every planning service works on the newest data

services:
  router:
    image: eclipse/zenoh:1.10.2
    # config/router-acl.json5 is a template naming the robot @ROBOT@ (unrendered it allows no mada
    # key): rendered here for MADA_ROBOT, so each service stays inside mada/<robot>/ (the follower
    # may put this robot's cmd_vel, no other's); then the image's router starts with it
    # (/entrypoint.sh in the official image, /zenohd.py in the offline stand-in)
    entrypoint:
      - /bin/sh
      - -c
      - >-
        case "$$MADA_ROBOT" in ""|*[!A-Za-z0-9_-]*)
        echo "router: MADA_ROBOT must be 1-64 letters, digits, _ or -, got '$$MADA_ROBOT'" >&2; exit 2;; esac;
        [ "$${#MADA_ROBOT}" -le 64 ] || { echo "router: MADA_ROBOT is longer than 64" >&2; exit 2; };
        sed "s/@ROBOT@/$$MADA_ROBOT/g" /config/router-acl.json5 > /tmp/router-acl.json5 || exit 1;
        if [ -x /entrypoint.sh ]; then exec /entrypoint.sh "$$@"; fi; exec python /zenohd.py "$$@"
      - router
    command: ["--config", "/tmp/router-acl.json5"]
    environment:
      MADA_ROBOT: ${MADA_ROBOT:-robot}
    volumes:
      - ./config:/config:ro
    secrets:
      - zenoh_users  # /run/secrets/zenoh_users: the user:password dictionary
    ports:
      - "7447:7447"
    healthcheck:
      # a TCP connect to the listening port, no zenoh session: busybox nc in the official
      # (Alpine) image, Python in the offline stand-in (README, docker compose)
      test: ["CMD-SHELL", "nc -z 127.0.0.1 7447 2>/dev/null || python -c \"import socket; socket.create_connection(('127.0.0.1', 7447), 2).close()\""]
      interval: 5s
      timeout: 3s
      retries: 5
      start_period: 30s

  perception:
    <<: *service
    command: ["mada-perception"]
    secrets:
      - source: zenoh_perception
        target: zenoh_client.json5
      - source: mada_state_key
        target: state.key
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.runtime.health", "--heartbeat", "/tmp/mada-heartbeat", "--max-age", "10",
             "perception"]

  planner:
    <<: *service
    command: ["mada-planner"]
    secrets:
      - source: zenoh_planner
        target: zenoh_client.json5
      - source: mada_state_key
        target: state.key

  follower:
    <<: *service
    command: ["mada-follower"]
    secrets:
      - source: zenoh_follower
        target: zenoh_client.json5
      - source: mada_state_key
        target: state.key
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.runtime.health", "--heartbeat", "/tmp/mada-heartbeat", "--max-age", "10",
             "follower"]

  simulator:
    <<: *service
    restart: on-failure  # a crashed simulator resumes the same mission from /state
    environment:
      <<: *env
      MADA_WRITABLE: /recordings:/state:/out
      MADA_MISSION_ID: ${MADA_MISSION_ID:-}  # empty: a new mission (or the one a crash interrupted)
      MADA_RESUME: ${MADA_RESUME:-0}  # 1: resume the last mission, also one stopped by Ctrl-C
    secrets:
      - source: zenoh_simulator
        target: zenoh_client.json5
      - source: mada_state_key
        target: state.key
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
      - --max-time
      - ${MADA_MAX_TIME:-600}
      - --out
      - /out
    volumes:
      - ./recordings:/recordings
      - ./out/state:/state
      - ./out/compose:/out
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.runtime.health", "--heartbeat", "/tmp/mada-heartbeat", "--max-age", "10",
             "simulator"]

  # ---- hardware profile: `docker compose --profile hardware up bridge` ------------------------
  perception-rt:
    <<: *realtime
    command: ["mada-perception"]
    secrets:
      - source: zenoh_perception
        target: zenoh_client.json5
      - source: mada_state_key
        target: state.key
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.runtime.health", "--heartbeat", "/tmp/mada-heartbeat", "--max-age", "10",
             "perception"]

  planner-rt:
    <<: *realtime
    command: ["mada-planner"]
    secrets:
      - source: zenoh_planner
        target: zenoh_client.json5
      - source: mada_state_key
        target: state.key

  follower-rt:
    <<: *realtime
    command: ["mada-follower"]
    secrets:
      - source: zenoh_follower
        target: zenoh_client.json5
      - source: mada_state_key
        target: state.key
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.runtime.health", "--heartbeat", "/tmp/mada-heartbeat", "--max-age", "10",
             "follower"]

  bridge:
    <<: *realtime
    restart: "no"  # never restart towards a real robot on its own
    depends_on:
      router:
        condition: service_healthy
      perception-rt:
        condition: service_started
      planner-rt:
        condition: service_started
      follower-rt:
        condition: service_started
    environment:
      <<: *env
      MADA_REALTIME: "1"
      MADA_WRITABLE: /recordings:/state:/out
    secrets:
      - source: zenoh_bridge
        target: zenoh_client.json5
      - source: mada_state_key
        target: state.key
    command:
      - mada-bridge
      - --map
      - ${MADA_ROBOT_MAP:-topic}  # or /maps/hall.yaml: a map_server file in MADA_MAPS_DIR
      - --ros-prefix
      - ${MADA_ROS_PREFIX:-/}
      - --pose-source
      - ${MADA_POSE_SOURCE:-odom}  # odom | amcl_pose | tf
      - --distro
      - ${MADA_ROS_DISTRO:-humble}  # jazzy: TwistStamped on cmd_vel
      - --cmd-vel-type
      - ${MADA_CMD_VEL_TYPE:-auto}  # auto (the distro's) | twist | twist_stamped
      - --laser-x
      - ${MADA_LASER_X:-0.0}  # used only when /tf_static has no base_link -> laser transform
      - --laser-y
      - ${MADA_LASER_Y:-0.0}
      - --laser-yaw
      - ${MADA_LASER_YAW:-0.0}
      - --visibility
      - ${MADA_VISIBILITY:-5.0}
      - --strategy
      - ${MADA_STRATEGY:-mada}
      - --max-time
      - ${MADA_MAX_TIME:-600}
      - --out
      - /out
    volumes:
      - ./recordings:/recordings
      - ./out/state:/state
      - ./out/hardware:/out
      - ${MADA_MAPS_DIR:-./config/maps}:/maps:ro
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.runtime.health", "--heartbeat", "/tmp/mada-heartbeat", "--max-age", "10",
             "bridge"]

# Zenoh credentials and the snapshots' signing key (never committed): `make secrets`, config/README.md.
secrets:
  mada_state_key:
    file: ./secrets/state.key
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
