# skillshot stack: `docker compose up` (or `podman-compose up`).
# Every service joins the bus through the Zenoh router; to put one on another host, run it
# there with SKILLSHOT_CONNECT=tcp/<this-host>:7447 (see README). The service list must
# match shared/services.py (tests/test_compose.py checks it).
name: skillshot

x-skillshot-service: &skillshot-service
  image: ${SKILLSHOT_IMAGE:-skillshot:latest}
  build:
    context: .
    args:
      BASE_IMAGE: ${SKILLSHOT_BASE_IMAGE:-python:3.11-slim-bookworm}
  environment: &skillshot-env
    SKILLSHOT_RUN_ID: ${SKILLSHOT_RUN_ID:-default}
    SKILLSHOT_CONNECT: tcp/router:7447
    SKILLSHOT_MODE: peer
  volumes:
    - datasets:/data/datasets
    - checkpoints:/data/checkpoints
  depends_on:
    router:
      condition: service_started
  restart: unless-stopped

services:
  router:
    # The official router image; override with ZENOH_ROUTER_IMAGE (e.g. a locally built one).
    image: ${ZENOH_ROUTER_IMAGE:-eclipse/zenoh:1.10.2}
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
    ports:
      - "7447:7447"
    restart: unless-stopped

  sim:
    <<: *skillshot-service
    command: ["sim", "--task", "stack3", "--instance", "r0"]
    healthcheck:
      test: ["CMD", "skillshot", "status", "--connect", "tcp/router:7447", "--require", "sim/r0"]
      interval: 10s
      timeout: 5s
      retries: 3

  recorder:
    <<: *skillshot-service
    command: ["recorder", "--instance", "0"]
    environment:
      <<: *skillshot-env
      SKILLSHOT_ROOT: /data/datasets
    healthcheck:
      test: ["CMD", "skillshot", "status", "--connect", "tcp/router:7447", "--require", "recorder/0"]
      interval: 10s
      timeout: 5s
      retries: 3

volumes:
  datasets:
  checkpoints:
