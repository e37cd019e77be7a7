# skillshot stack: `docker compose up` (or `podman-compose up`).
# Every service joins the bus through the Zenoh router; to put one on another host, run it
# there with SKILLSHOT_CONNECT=tcp/<this-host>:7447 (see README). The service list must
# match shared/services.py (tests/test_compose.py checks it). SKILLSHOT_TASK picks the task of
# sim, policy, value and shooter (default stack3).
name: skillshot

x-skillshot-service: &skillshot-service
  image: ${SKILLSHOT_IMAGE:-skillshot:latest}
  build:
    context: .
    args:
      BASE_IMAGE: ${SKILLSHOT_BASE_IMAGE:-python:3.11-slim-bookworm}
      # CPU torch by default; a CUDA host: SKILLSHOT_TORCH_INDEX=https://download.pytorch.org/whl/cu128
      TORCH_INDEX: ${SKILLSHOT_TORCH_INDEX:-https://download.pytorch.org/whl/cpu}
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
    # The official router image; override with ZENOH_ROUTER_IMAGE (e.g. a locally built one; the
    # skillshot image itself routes with the override file tests/containers/compose.router.yaml).
    image: ${ZENOH_ROUTER_IMAGE:-eclipse/zenoh:1.10.2}
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
    environment:
      SKILLSHOT_RUN_ID: ${SKILLSHOT_RUN_ID:-default}
    ports:
      - "${SKILLSHOT_ROUTER_PORT:-7447}:7447"
    restart: unless-stopped

  sim:
    <<: *skillshot-service
    command: ["sim", "--task", "${SKILLSHOT_TASK:-stack3}", "--instance", "r0"]
    environment:
      <<: *skillshot-env
      # cameras the sim renders; SKILLSHOT_CAMERAS= (empty) for a state-only stack
      SKILLSHOT_CAMERAS: ${SKILLSHOT_CAMERAS-front,wrist}
    healthcheck:
      test: ["CMD", "skillshot", "status", "--run-id", "${SKILLSHOT_RUN_ID:-default}", "--connect", "tcp/router:7447", "--require", "sim/r0"]
      interval: 10s
      timeout: 10s
      retries: 3
      start_period: 30s

  policy:
    <<: *skillshot-service
    command: ["policy", "--task", "${SKILLSHOT_TASK:-stack3}", "--instance", "0"]
    environment:
      <<: *skillshot-env
      SKILLSHOT_CHECKPOINT: ${SKILLSHOT_POLICY_CHECKPOINT:-}
      # the sampling temperature `skillshot improve --connect` runs Stack-3 and Drawer at (it refuses another)
      SKILLSHOT_NOISE_SCALE: ${SKILLSHOT_NOISE_SCALE:-0.3}
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu]
    healthcheck:
      test: ["CMD", "skillshot", "status", "--run-id", "${SKILLSHOT_RUN_ID:-default}", "--connect", "tcp/router:7447", "--require", "policy/0"]
      interval: 10s
      timeout: 10s
      retries: 3
      start_period: 30s

  skills:
    <<: *skillshot-service
    command: ["skills", "--instance", "0"]
    environment:
      <<: *skillshot-env
      SKILLSHOT_CHECKPOINT: ${SKILLSHOT_SKILLS_CHECKPOINT:-}
      SKILLSHOT_NOISE_SCALE: ${SKILLSHOT_NOISE_SCALE:-0.3}
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu]
    healthcheck:
      test: ["CMD", "skillshot", "status", "--run-id", "${SKILLSHOT_RUN_ID:-default}", "--connect", "tcp/router:7447", "--require", "skills/0"]
      interval: 10s
      timeout: 10s
      retries: 3
      start_period: 30s

  value:
    <<: *skillshot-service
    command: ["value", "--task", "${SKILLSHOT_TASK:-stack3}", "--instance", "0"]
    environment:
      <<: *skillshot-env
      SKILLSHOT_CHECKPOINT: ${SKILLSHOT_VALUE_CHECKPOINT:-}
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu]
    healthcheck:
      test: ["CMD", "skillshot", "status", "--run-id", "${SKILLSHOT_RUN_ID:-default}", "--connect", "tcp/router:7447", "--require", "value/0"]
      interval: 10s
      timeout: 10s
      retries: 3
      start_period: 30s

  judge:
    <<: *skillshot-service
    command: ["judge", "--instance", "0"]
    environment:
      <<: *skillshot-env
      SKILLSHOT_BACKEND: ${SKILLSHOT_JUDGE_BACKEND:-sim-truth}
      SKILLSHOT_MODEL: ${SKILLSHOT_JUDGE_MODEL:-}
      SKILLSHOT_BASE_URL: ${SKILLSHOT_JUDGE_BASE_URL:-}
      OPENAI_API_KEY: ${OPENAI_API_KEY:-}
      GEMINI_API_KEY: ${GEMINI_API_KEY:-}
    healthcheck:
      test: ["CMD", "skillshot", "status", "--run-id", "${SKILLSHOT_RUN_ID:-default}", "--connect", "tcp/router:7447", "--require", "judge/0"]
      interval: 10s
      timeout: 10s
      retries: 3
      start_period: 30s

  trainer:
    <<: *skillshot-service
    command: ["trainer", "--instance", "0"]
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu]
    healthcheck:
      test: ["CMD", "skillshot", "status", "--run-id", "${SKILLSHOT_RUN_ID:-default}", "--connect", "tcp/router:7447", "--require", "trainer/0"]
      interval: 10s
      timeout: 10s
      retries: 3
      start_period: 30s

  shooter:
    <<: *skillshot-service
    command: ["shooter", "--task", "${SKILLSHOT_TASK:-stack3}", "--instance", "r0"]
    healthcheck:
      test: ["CMD", "skillshot", "status", "--run-id", "${SKILLSHOT_RUN_ID:-default}", "--connect", "tcp/router:7447", "--require", "shooter/r0"]
      interval: 10s
      timeout: 10s
      retries: 3
      start_period: 30s

  recorder:
    <<: *skillshot-service
    command: ["recorder", "--instance", "0"]
    environment:
      <<: *skillshot-env
      SKILLSHOT_ROOT: /data/datasets
    healthcheck:
      test: ["CMD", "skillshot", "status", "--run-id", "${SKILLSHOT_RUN_ID:-default}", "--connect", "tcp/router:7447", "--require", "recorder/0"]
      interval: 10s
      timeout: 10s
      retries: 3
      start_period: 30s

volumes:
  datasets:
  checkpoints:
