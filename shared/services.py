"""The one list of skillshot's services. The CLI, the local launcher (`skillshot up`) and
the test that checks compose.yaml all read this table, so they cannot drift apart."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ServiceEntry:
    """How one service runs in the default stack."""

    module: str  # python package run with `python -m <module>` (and `skillshot <name>`)
    help: str  # one-line role, shown by `skillshot --help`
    args: tuple[str, ...] = ()  # extra flags the default stack passes (beyond run id / endpoints)
    gpu: bool = False  # wants a GPU reservation in compose.yaml
    instance: str = "0"  # instance name in the default stack


SERVICES: dict[str, ServiceEntry] = {
    "router": ServiceEntry("services.router", "Zenoh router: every other service connects to it"),
    "sim": ServiceEntry("services.sim", "simulated robot: observations, lock-step step/reset, privileged state",
                        args=("--task", "stack3"), instance="r0"),
    "policy": ServiceEntry("services.policy", "task policy server: observation -> action chunk (batched, hot reload)",
                           args=("--task", "stack3"), gpu=True),
    "skills": ServiceEntry("services.skills", "skill library server: one key per skill", gpu=True),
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
