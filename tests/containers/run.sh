#!/usr/bin/env bash
# The container suite (issue 8): the stack of compose.yaml for real, in Podman containers.
#
#   bash tests/containers/run.sh            # as root, on a Debian bookworm machine without Docker
#
# 1. installs podman, runc, debootstrap (apt) and podman-compose (a venv under $CACHE),
#    configures podman (runc, cgroupfs, no default rlimits) in /etc/containers/containers.conf;
# 2. builds the base image with debootstrap (tarball cached in $CACHE) and the skillshot image
#    from ./Dockerfile with the local CPU torch wheel and the host's CA bundle;
# 3. `podman-compose up` of compose.yaml under a unique project name, the router being the
#    skillshot image itself; waits until every service of shared/services.py is live and every
#    compose healthcheck passes;
# 4. end to end: tests/containers/shoot_once.py in a one-off container drives the sim and
#    publishes episode events; the recorded dataset in the `datasets` volume must validate;
# 5. the shooting job: `skillshot improve --connect` (1 tiny round) in a one-off container trains
#    the policy, skills and value model through the trainer service (the servers hot-reload the
#    announced checkpoints), shoots, retains, fine-tunes and evaluates; then `skillshot shoot`
#    rollouts must be recorded in the volume;
# 6. kill -9 of the sim container's process while a shooting rollout runs: `skillshot status
#    --require sim/r0` must fail, the rollout must end as failed-infrastructure (no hang), the
#    restart policy must bring the sim back and the next rollout must run; kill -9 of the recorder:
#    reported, restarted, and it appends to the same dataset;
# 7. two hosts: a second sim on its own isolated network, attached only through the router,
#    is driven and recorded the same way;
# 8. tears everything down (containers, networks, volumes; the images stay as a cache).
#
# Environment: SKILLSHOT_CACHE (default /var/cache/skillshot), SKILLSHOT_TORCH_WHEEL (the CPU
# torch wheel), SKILLSHOT_CONTAINERS_FRESH=1 (drop the cached base tarball and images first),
# SKILLSHOT_CONTAINERS_KEEP=1 (leave the stack running for inspection).
set -euo pipefail
cd "$(dirname "$0")/../.."
REPO=$(pwd)
CACHE=${SKILLSHOT_CACHE:-/var/cache/skillshot}
TORCH_WHEEL=${SKILLSHOT_TORCH_WHEEL:-/opt/wheels/torch-2.13.0+cpu-cp311-cp311-manylinux_2_28_x86_64.whl}
CA_BUNDLE=${SKILLSHOT_CA_BUNDLE:-/etc/ssl/certs/ca-certificates.crt}
BASE_IMAGE=localhost/skillshot-base:bookworm
BASE_TAR=$CACHE/skillshot-base-bookworm.tar
IMAGE=localhost/skillshot:containers-test
PODMAN_COMPOSE_VERSION=1.6.0
PROJECT=skct$(date +%s)$$
NET=${PROJECT}_default
FAR_NET=${PROJECT}_far
PROBE=${PROJECT}_probe
FAR_SIM=${PROJECT}_far_sim
RUN_ID=containers  # not "default": checks that the run id reaches every service and healthcheck
TASK=drawer  # short episodes; compose.yaml hands it to sim, policy, value and shooter
# the shooting job: a tiny `skillshot improve` (what runs is what users run, only smaller)
IMPROVE_ARGS=(--task "$TASK" --rounds 1 --demos 2 --skill-demos 2 --labelled-rollouts 3 --rollouts 2
              --eval-episodes 2 --policy-steps 30 --skill-steps 30 --value-steps 30 --finetune-steps 10
              --batch-size 32 --threads 1)
ROUTER_PORT=7447  # replaced by a free port in stack_up (another stack may hold 7447)
LIVE_TARGET_S=60
BUILD_TARGET_S=600

SUITE_START=$(date +%s)
RESULTS=()
FAILED=0
WORK=$(mktemp -d /tmp/skillshot-containers.XXXXXX)

log() { printf '[containers %(%H:%M:%S)T] %s\n' -1 "$*"; }
record() { RESULTS+=("$(printf '%-4s %-44s %s' "$1" "$2" "${3:-}")"); [ "$1" != FAIL ] || FAILED=1; }

# check NAME FUNCTION: run it with errexit on, record PASS/FAIL (and LAST_RC), keep going.
# Never call it inside `if`, `||` or `&&`: bash ignores errexit in everything run from there,
# and a failing step in the middle of FUNCTION would go unnoticed.
check() {
    local name=$1 rc t0=$SECONDS; shift
    log "--- $name"
    set +e
    ( set -e; "$@" )
    rc=$?
    set -e
    if [ $rc -eq 0 ]; then record PASS "$name" "$((SECONDS - t0)) s"; else record FAIL "$name" "exit $rc"; fi
    LAST_RC=$rc
}
# need NAME FUNCTION: like check, but nothing after it can run without it.
need() {
    check "$@"
    [ "$LAST_RC" = 0 ] || { log "FATAL: $1 failed; stopping"; exit 1; }
}

# compose.yaml as users run it, plus: the skillshot image as the router (no registry here), and
# on a machine without an NVIDIA GPU the GPU reservations reset (the services fall back to CPU).
compose() {
    local files=(-f "$REPO/compose.yaml" -f "$REPO/tests/containers/compose.router.yaml")
    [ -f "$WORK/compose.cpu.yaml" ] && files+=(-f "$WORK/compose.cpu.yaml")
    # a state-only stack (SKILLSHOT_CAMERAS empty), as `skillshot improve` runs by default
    SKILLSHOT_IMAGE=$IMAGE ZENOH_ROUTER_IMAGE=$IMAGE SKILLSHOT_ROUTER_PORT=$ROUTER_PORT SKILLSHOT_RUN_ID=$RUN_ID \
        SKILLSHOT_TASK=$TASK SKILLSHOT_CAMERAS="" "$CACHE/venv/bin/podman-compose" --project-name "$PROJECT" "${files[@]}" "$@"
}
write_cpu_override() {
    [ -e /dev/nvidia0 ] && return 0
    "$CACHE/venv/bin/python" - "$REPO/compose.yaml" >"$WORK/compose.cpu.yaml" <<'PY'
import sys, yaml
services = yaml.safe_load(open(sys.argv[1]))["services"]
gpu = [n for n, s in services.items() if (s.get("deploy") or {}).get("resources", {}).get("reservations", {}).get("devices")]
print("# generated by tests/containers/run.sh: no GPU on this machine")
print("services:" if gpu else "{}")
for name in gpu:
    print(f"  {name}:\n    deploy: !reset {{}}")
PY
    grep -q '^  ' "$WORK/compose.cpu.yaml" && log "no GPU: resetting the GPU reservations of $(grep -c '^  [a-z]' "$WORK/compose.cpu.yaml") service(s)"
    return 0
}
# the container of one compose service (podman-compose names them <project>_<service>_1)
ctr() { podman ps -a --filter "label=io.podman.compose.project=$PROJECT" \
            --filter "label=io.podman.compose.service=$1" --format '{{.Names}}' | head -n1; }
probe() { podman exec "$PROBE" skillshot "$@"; }
status_require() {
    local args=(status --run-id "$RUN_ID" --connect tcp/router:7447 --timeout 1.5)
    for member in "$@"; do args+=(--require "$member"); done
    probe "${args[@]}"
}
# a one-off container on network $1 running one of the suite's scripts (tests/containers/*.py)
script() {
    local net=$1 name=$2; shift 2
    podman run --rm --network "$net" -v "$REPO/tests/containers:/work:ro,Z" \
        --entrypoint python "$IMAGE" "/work/$name" --run-id "$RUN_ID" "$@"
}
shoot() { local net=$1; shift; script "$net" shoot_once.py --task "$TASK" "$@"; }
# a one-off skillshot command on the stack's network with the stack's two volumes mounted
job() {
    podman run --rm --network "$NET" -v "${PROJECT}_datasets:/data/datasets" \
        -v "${PROJECT}_checkpoints:/data/checkpoints" "$IMAGE" "$@"
}
dataset() {
    podman run --rm -v "${PROJECT}_datasets:/data/datasets:ro" "$IMAGE" dataset "$@"
}

cleanup() {
    local rc=$?
    trap - EXIT INT TERM
    if [ "${SKILLSHOT_CONTAINERS_KEEP:-0}" = 1 ]; then
        log "SKILLSHOT_CONTAINERS_KEEP=1: leaving project $PROJECT running"
    elif command -v podman >/dev/null; then
        log "tearing down project $PROJECT"
        podman rm -f -t 0 "$PROBE" >/dev/null 2>&1 || true
        podman rm -f -t 2 "$FAR_SIM" >/dev/null 2>&1 || true
        if [ -x "$CACHE/venv/bin/podman-compose" ]; then
            compose down -v -t 3 >"$WORK/down.log" 2>&1 || true
        fi
        # whatever the compose teardown missed (a failed start, a restart in flight)
        podman ps -aq --filter "label=io.podman.compose.project=$PROJECT" | xargs -r podman rm -f -t 2 >/dev/null 2>&1 || true
        podman network rm -f "$FAR_NET" "$NET" >/dev/null 2>&1 || true
        podman volume ls -q --filter "label=io.podman.compose.project=$PROJECT" | xargs -r podman volume rm -f >/dev/null 2>&1 || true
        podman volume rm -f "${PROJECT}_datasets" "${PROJECT}_checkpoints" >/dev/null 2>&1 || true
        local left
        left=$( (podman ps -a --format '{{.Names}}'; podman network ls --format '{{.Name}}'; podman volume ls --format '{{.Name}}') | grep -c "^$PROJECT" || true)
        [ "$left" = 0 ] || { log "teardown left $left objects of $PROJECT"; rc=1; }
    fi
    rm -rf "$WORK"
    echo
    echo "=== container suite summary ($(( $(date +%s) - SUITE_START )) s) ==="
    printf '%s\n' "${RESULTS[@]}"
    [ "$FAILED" = 0 ] && [ $rc -eq 0 ] || { echo "container suite: FAILED"; exit 1; }
    echo "container suite: all passed"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

# --- 1. tools ---------------------------------------------------------------------------------

install_tools() {
    local missing=()
    # netavark sets up the bridge network with iptables, which a minimal Debian does not have
    # ("netavark: No such file or directory" on the first container run)
    for pkg in podman runc debootstrap netavark aardvark-dns iptables python3-venv; do
        dpkg -s "$pkg" >/dev/null 2>&1 || missing+=("$pkg")
    done
    if [ ${#missing[@]} -gt 0 ]; then
        log "apt-get install ${missing[*]}"
        apt-get update -q >/dev/null
        DEBIAN_FRONTEND=noninteractive apt-get install -y -q "${missing[@]}" >/dev/null
    fi
    local conf=/etc/containers/containers.conf
    # crun fails on this host's hybrid cgroups and rlimits are refused: runc, cgroupfs, no ulimits.
    if ! grep -qs '^runtime = "runc"' $conf || ! grep -qs '^default_ulimits = \[\]' $conf \
            || ! grep -qs '^cgroup_manager = "cgroupfs"' $conf; then
        [ -f $conf ] && cp $conf "$conf.bak.$(date +%s)"
        mkdir -p /etc/containers
        cat >$conf <<'EOF'
# written by skillshot tests/containers/run.sh
[containers]
default_ulimits = []

[engine]
runtime = "runc"
cgroup_manager = "cgroupfs"
events_logger = "file"

[network]
network_backend = "netavark"
EOF
        log "wrote $conf"
    fi
    if ! "$CACHE/venv/bin/podman-compose" version 2>/dev/null | grep -q "podman-compose version $PODMAN_COMPOSE_VERSION"; then
        mkdir -p "$CACHE"
        python3 -m venv "$CACHE/venv"
        "$CACHE/venv/bin/pip" install -q "podman-compose==$PODMAN_COMPOSE_VERSION"
    fi
    podman info --format 'podman {{.Version.Version}}: runtime {{.Host.OCIRuntime.Name}}, cgroups {{.Host.CgroupManager}}, network {{.Host.NetworkBackend}}'
    [ "$(podman info --format '{{.Host.OCIRuntime.Name}}')" = runc ]
    "$CACHE/venv/bin/podman-compose" version | head -n1
}

fresh_state() {  # as on a fresh machine (apt packages and containers.conf stay)
    log "SKILLSHOT_CONTAINERS_FRESH=1: removing $CACHE, the images and their build cache"
    podman rmi -f "$IMAGE" "$BASE_IMAGE" >/dev/null 2>&1 || true
    podman image prune -f --filter label=org.opencontainers.image.title=skillshot >/dev/null 2>&1 || true
    rm -rf "$CACHE"
}

# --- 2. images --------------------------------------------------------------------------------

build_base() {
    if podman image exists "$BASE_IMAGE"; then
        log "$BASE_IMAGE exists"
        return
    fi
    if [ ! -s "$BASE_TAR" ]; then
        local root="$WORK/rootfs"
        log "debootstrap bookworm (minbase + python3) into $root"
        debootstrap --variant=minbase --include=python3,python3-venv,ca-certificates \
            bookworm "$root" http://deb.debian.org/debian >"$WORK/debootstrap.log" 2>&1 \
            || { tail -n 20 "$WORK/debootstrap.log"; return 1; }
        rm -rf "$root"/var/cache/apt/archives/*.deb "$root"/var/lib/apt/lists/*
        mkdir -p "$CACHE"
        tar -C "$root" --numeric-owner -cf "$BASE_TAR.tmp" . && mv "$BASE_TAR.tmp" "$BASE_TAR"
        rm -rf "$root"
    fi
    podman import "$BASE_TAR" "$BASE_IMAGE" >/dev/null
    podman run --rm "$BASE_IMAGE" python3 --version
}

build_image() {
    # The build context: the project as .dockerignore sees it, plus wheels/ (the CPU torch
    # wheel: no CUDA download) and certs/ (the host's CA bundle, for pip behind this proxy).
    local ctx="$WORK/context" t0=$SECONDS
    mkdir -p "$CACHE"
    mkdir -p "$ctx/wheels" "$ctx/certs"
    tar -C "$REPO" -c --exclude=__pycache__ --exclude='*.pyc' \
        Dockerfile .dockerignore pyproject.toml constraints.txt README.md shared sim services | tar -C "$ctx" -x
    [ -f "$TORCH_WHEEL" ] || { echo "torch wheel $TORCH_WHEEL missing"; return 1; }
    ln "$TORCH_WHEEL" "$ctx/wheels/" 2>/dev/null || cp "$TORCH_WHEEL" "$ctx/wheels/"
    # cp -p: buildah's layer cache keys on file times as well as contents
    if [ -f "$CA_BUNDLE" ]; then cp -p "$CA_BUNDLE" "$ctx/certs/host-ca-bundle.crt"; fi
    podman build --build-arg BASE_IMAGE="$BASE_IMAGE" --build-arg TORCH_INDEX= \
        -t "$IMAGE" "$ctx" >"$CACHE/build.log" 2>&1 || { tail -n 40 "$CACHE/build.log"; return 1; }
    echo "build log: $CACHE/build.log ($(grep -c 'Using cache' "$CACHE/build.log" || true) cached steps)"
    BUILD_S=$((SECONDS - t0))
    IMAGE_SIZE=$(podman image inspect "$IMAGE" --format '{{.Size}}')
    log "image $IMAGE built in ${BUILD_S} s; size $((IMAGE_SIZE / 1000000)) MB"
    echo "$BUILD_S" >"$WORK/build_s"; echo "$IMAGE_SIZE" >"$WORK/image_size"
    podman run --rm -e MUJOCO_GL=egl --entrypoint python "$IMAGE" -c \
        'import torch, mujoco, zenoh; from sim.env import Env; e = Env("stack3"); o = e.reset(seed=0); print("torch", torch.__version__, "mujoco", mujoco.__version__, "render ok")'
    [ "$BUILD_S" -le "$BUILD_TARGET_S" ] || { echo "build took ${BUILD_S} s > ${BUILD_TARGET_S} s"; return 1; }
}

# --- 3. the stack -----------------------------------------------------------------------------

free_port() { python3 -c 'import socket; s = socket.socket(); s.bind(("", 0)); print(s.getsockname()[1])'; }

expected_members() {  # role/instance of every service in shared/services.py, from the image
    podman run --rm --entrypoint python "$IMAGE" -c \
        'from shared.services import SERVICES; print(" ".join(f"{n}/{e.instance}" for n, e in SERVICES.items()))'
}

# Podman schedules healthchecks with systemd timers; there is no systemd here, so the suite runs
# each service's compose healthcheck itself (`podman healthcheck run`) until it passes.
healthy_within() {  # CONTAINER DEADLINE(epoch s)
    until podman healthcheck run "$1" >/dev/null 2>&1; do
        [ "$(date +%s)" -lt "$2" ] || return 1
        sleep 1
    done
}

stack_up() {
    ROUTER_PORT=$(free_port)
    echo "$ROUTER_PORT" >"$WORK/router_port"
    EXPECTED=$(expected_members)
    log "services: $EXPECTED (router published on host port $ROUTER_PORT)"
    write_cpu_override
    # the services of shared/services.py (compose.yaml may already hold blocks of services to come)
    local names t0 deadline now
    names=$(for m in $EXPECTED; do echo "${m%%/*}"; done)
    t0=$(date +%s.%N)
    # shellcheck disable=SC2086
    compose up -d --no-build $names >"$WORK/up.log" 2>&1 || { tail -n 30 "$WORK/up.log"; return 1; }
    podman run -d --name "$PROBE" --network "$NET" --entrypoint sleep "$IMAGE" infinity >/dev/null
    deadline=$(( $(date +%s) + LIVE_TARGET_S + 30 ))
    # shellcheck disable=SC2086
    until status_require $EXPECTED >/dev/null 2>&1; do
        if [ "$(date +%s)" -ge $deadline ]; then
            status_require $EXPECTED || true
            compose ps || true
            for s in $names; do echo "--- logs $s"; podman logs --tail 20 "$(ctr "$s")" 2>&1 || true; done
            return 1
        fi
        sleep 0.5
    done
    now=$(date +%s.%N)
    LIVE_S=$(python3 -c "print(f'{$now - $t0:.1f}')")
    echo "$LIVE_S" >"$WORK/live_s"
    # shellcheck disable=SC2086
    status_require $EXPECTED
    log "compose up -> all live in ${LIVE_S} s"
    python3 -c "import sys; sys.exit(0 if $LIVE_S <= $LIVE_TARGET_S else 1)" \
        || { echo "all live after ${LIVE_S} s > ${LIVE_TARGET_S} s"; return 1; }
}

compose_healthy() {
    local deadline=$(( $(date +%s) + 120 )) s c st bad=0
    for s in $SERVICE_NAMES; do
        c=$(ctr "$s")
        [ -n "$c" ] || { echo "$s: no container"; bad=1; continue; }
        if [ "$(podman inspect "$c" --format '{{if .Config.Healthcheck}}yes{{end}}')" = yes ]; then
            healthy_within "$c" "$deadline" || true
        fi
        st=$(podman inspect "$c" --format '{{.State.Status}} {{if .Config.Healthcheck}}{{.State.Health.Status}}{{else}}(no healthcheck){{end}} restart={{.HostConfig.RestartPolicy.Name}}')
        echo "$s: $st"
        case $st in *unhealthy*|*starting*)
            bad=1
            podman inspect "$c" --format '{{range .State.Health.Log}}{{.ExitCode}} {{.Output}}{{end}}' | tail -n 5 ;;
        esac
        case $st in running*) ;; *) bad=1 ;; esac
    done
    return $bad
}

# --- 4. end to end ----------------------------------------------------------------------------

episodes_in() {  # committed episodes of the dataset at $1 (inside the datasets volume)
    dataset info --json "$1" | python3 -c 'import json, sys; print(json.load(sys.stdin)["episodes"])'
}

end_to_end() {
    shoot "$NET" --connect tcp/router:7447 --robot r0 --episodes 2 --steps 16 --seed 0
    dataset validate "/data/datasets/$RUN_ID/containers/r0"
    local n
    n=$(episodes_in "/data/datasets/$RUN_ID/containers/r0")
    echo "datasets volume: /data/datasets/$RUN_ID/containers/r0 holds $n episodes"
    [ "$n" -eq 2 ]
}

# --- 5. kill and recover ----------------------------------------------------------------------

# kill_service SERVICE MEMBER: kill -9 of the service's process (a crash, not `podman stop`, which
# the restart policy rightly ignores); a `skillshot status --require MEMBER --until-missing` watcher,
# started before the kill, must see the member's liveliness token drop (polling `status` could miss
# an outage shorter than one poll: a light service's container restarts in seconds), then the
# restart policy must bring the container back and the member must be live again.

# watch_missing MEMBER: start that watcher (WATCHER: its pid, WATCH: its output, WATCH_MEMBER: MEMBER).
watch_missing() {
    local member=$1 attempt deadline
    WATCH=$(mktemp) WATCH_MEMBER=$member
    # A probe's first connect to the router failed once in CI ("Unable to connect to any of
    # [tcp/router:7447]") while every service stayed connected: a watcher that exits before it watches is started
    # again, three times at most. Its retry took 13 s once, so a step that kills mid-job starts it before the job.
    for attempt in 1 2 3; do
        probe status --run-id "$RUN_ID" --connect tcp/router:7447 --timeout 10 --require "$member" \
            --until-missing 90 >"$WATCH" 2>&1 &
        WATCHER=$!
        deadline=$((SECONDS + 60))
        until grep -q '^watching' "$WATCH" || ! kill -0 "$WATCHER" 2>/dev/null || [ $SECONDS -ge $deadline ]; do
            sleep 0.2
        done
        grep -q '^watching' "$WATCH" && return 0
        echo "the liveliness watcher did not start (attempt $attempt):"; cat "$WATCH"
        kill "$WATCHER" 2>/dev/null || true  # it has usually exited already (under set -e a failed kill ends the step)
        [ "$attempt" -lt 3 ] || return 1
        sleep 1
    done
}

# The watcher a step started for MEMBER is used; otherwise one is started now.
kill_service() {
    local service=$1 member=$2 c pid restarts t0 deadline
    c=$(ctr "$service")
    pid=$(podman inspect "$c" --format '{{.State.Pid}}')
    restarts=$(podman inspect "$c" --format '{{.RestartCount}}')
    if [ -z "${WATCHER:-}" ] || [ "${WATCH_MEMBER:-}" != "$member" ] || ! kill -0 "$WATCHER" 2>/dev/null; then
        [ -z "${WATCHER:-}" ] || kill "$WATCHER" 2>/dev/null || true  # a failed step's watcher on another member
        watch_missing "$member" || return 1
    fi
    local watcher=$WATCHER watch=$WATCH
    WATCHER=""
    log "kill -9 of $service's process (container $c, host pid $pid)"
    t0=$SECONDS
    kill -9 "$pid"
    wait "$watcher" || { cat "$watch"; echo "the stack never reported $member missing"; return 1; }
    echo "stack reports $member missing $((SECONDS - t0)) s after the kill ($(tail -n 1 "$watch"))"
    rm -f "$watch"
    deadline=$((SECONDS + 90))
    until status_require "$member" >/dev/null 2>&1; do
        [ $SECONDS -lt $deadline ] || { podman ps -a --filter "name=$c"; podman logs --tail 20 "$c"; return 1; }
        sleep 0.5
    done
    status_require "$member"
    local now
    now=$(podman inspect "$c" --format '{{.RestartCount}}')
    echo "$member live again $((SECONDS - t0)) s after the kill (restart policy: restart count $restarts -> $now)"
    [ "$now" -gt "$restarts" ]
}

# The shooting job of a user: a tiny improvement round on the running stack. The JSON line it
# ends with, and its results.json (written into the checkpoints volume), must show every rollout
# accounted for and no failing service.
shooting_job() {
    local log=$WORK/improve.log
    job improve --connect tcp/router:7447 --run-id "$RUN_ID" --out /data "${IMPROVE_ARGS[@]}" 2>&1 \
        | tr '\r' '\n' | grep -v 'it/s]$' | tee "$log" | grep -E '^\[|skillshot improve|unaided' || true
    grep -q '"final_success"' "$log" || { tail -n 30 "$log"; return 1; }
    podman run --rm -v "${PROJECT}_checkpoints:/data/checkpoints:ro" --entrypoint python "$IMAGE" -c '
import glob, json, sys
ids = sorted(glob.glob("/data/checkpoints/*/meta.json"))
kinds = sorted({json.load(open(p))["kind"] for p in ids})
print(f"checkpoints volume: {len(ids)} checkpoints, kinds {kinds}")
sys.exit(0 if {"policy", "skill", "value"} <= set(kinds) else 1)'
    # shooting rollouts (critic, judge, skills) and one of the policy alone: all recorded or discarded
    local out
    out=$(job shoot --connect tcp/router:7447 --run-id "$RUN_ID" --seeds 500-501 --dataset shoot --flush | tail -n 1)
    echo "shooting rollouts: $out"
    out=$(job shoot --connect tcp/router:7447 --run-id "$RUN_ID" --seeds 502 --dataset shoot --no-shoot --flush \
          | tail -n 1)
    echo "unaided rollout: $out"
    dataset validate "/data/datasets/$RUN_ID/shoot/r0"
    local n
    n=$(episodes_in "/data/datasets/$RUN_ID/shoot/r0")
    echo "datasets volume: /data/datasets/$RUN_ID/shoot/r0 holds $n episodes"
    [ "$n" -ge 1 ]
}

# kill -9 of the sim while a shooting rollout runs: the stack reports it, the rollout ends as
# failed-infrastructure instead of hanging, the restart policy brings the sim back, the next runs.
kill_sim() {
    local cue=$WORK/await.log bg=$WORK/shoot_killed.log deadline
    watch_missing sim/r0 || return 1
    script "$NET" await_event.py --connect tcp/router:7447 --robot r0 --kind episode_start --timeout 120 \
        >"$cue" 2>&1 &
    local cue_pid=$!
    deadline=$((SECONDS + 60))
    until grep -q '"ready"' "$cue"; do
        [ $SECONDS -lt $deadline ] && kill -0 "$cue_pid" 2>/dev/null || { cat "$cue"; return 1; }
        sleep 0.2
    done
    # several rollouts, so one is surely running when the cue arrives: that one must end as
    # failed-infrastructure (never hang); the shooter waits (bounded) for the restarted sim, so
    # the later ones must run again
    job shoot --connect tcp/router:7447 --run-id "$RUN_ID" --seeds 600-607 --dataset killed --timeout 60 \
        >"$bg" 2>&1 &
    local shoot_pid=$!
    wait "$cue_pid" || { cat "$cue"; return 1; }
    kill_service sim sim/r0
    local t0=$SECONDS
    wait "$shoot_pid" || { echo "the interrupted shoot job failed:"; tail -n 20 "$bg"; return 1; }
    echo "interrupted job ended $((SECONDS - t0)) s after the sim was back: $(tail -n 1 "$bg")"
    grep -q '"failed-infrastructure": [1-9]' "$bg" || { tail -n 20 "$bg"; return 1; }
    grep -Eq '"(complete|incomplete|discarded)": [1-9]' "$bg" || { echo "no rollout ran after the restart"; return 1; }
    local out
    out=$(job shoot --connect tcp/router:7447 --run-id "$RUN_ID" --seeds 601 --dataset killed --no-shoot --flush \
          | tail -n 1)
    echo "next rollout: $out"
    case $out in *'"recorded": 1'*) ;; *) return 1 ;; esac
    dataset validate "/data/datasets/$RUN_ID/killed/r0"
}

kill_recorder() {
    kill_service recorder recorder/0
    # the restarted recorder reopens the dataset in the volume and appends to it
    local before n
    before=$(episodes_in "/data/datasets/$RUN_ID/containers/r0")
    shoot "$NET" --connect tcp/router:7447 --robot r0 --episodes 1 --steps 16 --seed 9
    dataset validate "/data/datasets/$RUN_ID/containers/r0"
    n=$(episodes_in "/data/datasets/$RUN_ID/containers/r0")
    echo "datasets volume: r0 holds $n episodes (was $before)"
    [ "$n" -eq $((before + 1)) ]
}

# --- 6. two hosts -----------------------------------------------------------------------------

two_hosts() {
    local router ip
    router=$(ctr router)
    # an isolated bridge: its containers reach the stack's network only through the router
    podman network create --opt isolate=true "$FAR_NET" >/dev/null
    podman network connect "$FAR_NET" "$router"
    ip=$(podman inspect "$router" --format "{{(index .NetworkSettings.Networks \"$FAR_NET\").IPAddress}}")
    log "router is $ip on $FAR_NET; starting sim r1 there"
    podman run -d --name "$FAR_SIM" --network "$FAR_NET" -e SKILLSHOT_RUN_ID="$RUN_ID" \
        -e SKILLSHOT_CONNECT="tcp/$ip:7447" -e SKILLSHOT_MODE=peer \
        -e SKILLSHOT_CAMERAS="" "$IMAGE" sim --task "$TASK" --instance r1 >/dev/null
    # the far side cannot reach the recorder directly (as on another host behind the router)
    local recorder_ip
    recorder_ip=$(podman inspect "$(ctr recorder)" --format "{{(index .NetworkSettings.Networks \"$NET\").IPAddress}}")
    if podman exec "$FAR_SIM" python -c "import socket; socket.create_connection(('$recorder_ip', 7447), timeout=2)" 2>/dev/null \
       || podman exec "$FAR_SIM" python -c "import socket; socket.gethostbyname('recorder')" 2>/dev/null; then
        echo "note: the far network is not isolated from the stack's network"
    else
        echo "far network isolated: recorder ($recorder_ip) unreachable from $FAR_SIM"
    fi
    local deadline=$((SECONDS + 60))
    until status_require sim/r1 >/dev/null 2>&1; do
        [ $SECONDS -lt $deadline ] || { podman logs --tail 30 "$FAR_SIM"; return 1; }
        sleep 0.5
    done
    status_require sim/r1
    shoot "$NET" --connect tcp/router:7447 --robot r1 --episodes 1 --steps 16 --seed 3
    dataset validate "/data/datasets/$RUN_ID/containers/r1"
    [ "$(episodes_in "/data/datasets/$RUN_ID/containers/r1")" -eq 1 ]
    # and the other way round: a client on the far network drives the stack's sim r0
    shoot "$FAR_NET" --connect "tcp/$ip:7447" --robot r0 --episodes 1 --steps 8 --seed 11
}

# --- the suite --------------------------------------------------------------------------------

log "project $PROJECT, cache $CACHE, work $WORK"
if [ "${SKILLSHOT_CONTAINERS_FRESH:-0}" = 1 ] && command -v podman >/dev/null; then fresh_state; fi
need "install podman, runc, debootstrap, podman-compose" install_tools
need "base image (debootstrap, cached tarball)" build_base
need "skillshot image (Dockerfile)" build_image
BUILD_S=$(cat "$WORK/build_s"); IMAGE_SIZE=$(cat "$WORK/image_size")
need "compose up: all services live" stack_up
ROUTER_PORT=$(cat "$WORK/router_port"); LIVE_S=$(cat "$WORK/live_s")
EXPECTED=$(expected_members)
SERVICE_NAMES=$(for m in $EXPECTED; do echo "${m%%/*}"; done)
check "compose healthchecks healthy" compose_healthy
check "end to end: episodes recorded + validated" end_to_end
check "shooting job: improve round + shoot, recorded" shooting_job
check "kill -9 sim mid-rollout: reported, restarted" kill_sim
check "kill -9 recorder: reported, restarted, appends" kill_recorder
check "two hosts: sim on a far network via router" two_hosts
record INFO "image build (from local base)" "${BUILD_S} s (target <= ${BUILD_TARGET_S} s)"
record INFO "image size" "$((IMAGE_SIZE / 1000000)) MB"
record INFO "compose up -> all live" "${LIVE_S} s (target <= ${LIVE_TARGET_S} s)"
