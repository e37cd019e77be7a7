"""The one list of skillshot's services. The CLI, the local launcher (`skillshot up`) and
the test that checks compose.yaml all read this table, so they cannot drift apart."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass


@dataclass(frozen=True)
class ServiceEntry:
    """How one service runs in the default stack."""

    module: str  # python package run with `python -m <module>` (and `skillshot <name>`)
    help: str  # one-line role, shown by `skillshot --help`
    args: tuple[str, ...] = ()  # extra flags the default stack passes (beyond run id / endpoints)
    gpu: bool = False  # wants a GPU reservation in compose.yaml
    instance: str = "0"  # instance name in the default stack
    # SKILLSHOT_<FIELD> settings the default stack gives it, as compose.yaml's `${VAR:-default}`: the same
    # variable set in the launching environment wins, and a flag wins over both.
    env: tuple[tuple[str, str], ...] = ()


# The default stack runs Stack-3, whose policy and skills `skillshot improve` samples at noise scale 0.3
# (services.improve.config.TASK_NOISE_SCALES; a run with --connect refuses a stack sampling otherwise).
CHUNK_SAMPLING = (("SKILLSHOT_NOISE_SCALE", "0.3"),)

SERVICES: dict[str, ServiceEntry] = {
    "router": ServiceEntry("services.router", "Zenoh router: every other service connects to it"),
    "sim": ServiceEntry("services.sim", "simulated robot: observations, lock-step step/reset, privileged state",
                        args=("--task", "stack3"), instance="r0"),
    "policy": ServiceEntry("services.policy", "task policy server: observation -> action chunk (batched, hot reload)",
                           args=("--task", "stack3"), gpu=True, env=CHUNK_SAMPLING),
    "skills": ServiceEntry("services.skills", "skill library server: one key per skill", gpu=True,
                           env=CHUNK_SAMPLING),
    "value": ServiceEntry("services.value", "value critic: V(observation, chunk) decides when to shoot",
                          args=("--task", "stack3"), gpu=True),
    "judge": ServiceEntry("services.judge", "judge: select the stage/skill to repair, verify repairs, check "
                          "completion (sim-truth, OpenAI-compatible or Gemini backend)"),
    "trainer": ServiceEntry("services.trainer", "trains / fine-tunes models on request; announces checkpoints",
                            gpu=True),
    "shooter": ServiceEntry("services.shooter", "runs rollouts: policy acts, the critic triggers skill trials, "
                            "the judge verifies", args=("--task", "stack3"), instance="r0"),
    "recorder": ServiceEntry("services.recorder", "writes every episode of the run to LeRobot v3 datasets; Rerun"),
}

ROUTER = "router"
# One of each per robot (instances r0, r1, ...); the other services are shared by every robot.
ROBOT_SERVICES = ("sim", "shooter")
# Shared servers every robot's shooter asks for chunks and values, one request at a time per robot.
MODEL_SERVERS = ("policy", "skills", "value")


def robot_ids(count: int) -> tuple[str, ...]:
    """The instances of ``count`` robots' sims and shooters: ``r0`` (the default stack's), ``r1``, ..."""
    if count < 1:
        raise ValueError(f"a stack has at least one robot, got {count}")
    return tuple(f"r{i}" for i in range(count))


def live_robots(live: Iterable[tuple[str, str]]) -> int:
    """How many robots a running stack has: the live (role, instance) pairs hold a sim and a shooter for
    each of r0 .. r{n-1} (a gap ends the count)."""
    live = set(live)
    count = 0
    while all((name, f"r{count}") in live for name in ROBOT_SERVICES):
        count += 1
    return count


def robot_instances(count: int) -> dict[str, tuple[str, ...]]:
    """``launch``'s ``instances`` for a stack of ``count`` robots."""
    return {name: robot_ids(count) for name in ROBOT_SERVICES}


def model_server_args(count: int) -> dict[str, list[str]]:
    """The model servers' flags in a stack of ``count`` robots: with more than one, a batch holds at most one
    request per robot and always runs at that size, so a robot's chunks and values do not depend on what the
    others ask alongside (services/serving/noise.py). One robot's requests never share a batch."""
    if count < 2:
        return {}
    return {name: ["--max-batch", str(count), "--fixed-batch"] for name in MODEL_SERVERS}
