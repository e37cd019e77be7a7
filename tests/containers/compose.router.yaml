# Compose override: the skillshot image itself as the Zenoh router (where eclipse/zenoh cannot be
# pulled). Use with ZENOH_ROUTER_IMAGE=<the skillshot image>:
#   ZENOH_ROUTER_IMAGE=localhost/skillshot:latest podman-compose \
#       -f compose.yaml -f tests/containers/compose.router.yaml up -d
services:
  router:
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
    healthcheck:
      test: ["CMD", "skillshot", "status", "--run-id", "${SKILLSHOT_RUN_ID:-default}", "--connect", "tcp/127.0.0.1:7447", "--require", "router/0"]
      interval: 10s
      timeout: 10s
      retries: 3
