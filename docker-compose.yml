# The full mada stack: a Zenoh router and the four services, one image for all of them.
#   docker compose up                      # simulated mission; recordings in ./recordings/<mission_id>/
#   MADA_MAP=large MADA_SEED=3 docker compose up
# Each service writes recordings/<mission_id>/<service>.rrd; `rerun recordings/<id>/*.rrd` merges them.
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
