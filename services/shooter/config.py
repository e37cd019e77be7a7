"""Settings of a shooter (one per robot)."""

from __future__ import annotations

import dataclasses

from services.shooter.loop import ShootingParams
from shared.keys import check_segment
from shared.service import ServiceConfig, option


@dataclasses.dataclass(frozen=True)
class ShooterConfig(ServiceConfig):
    """Runs rollouts on one robot: the policy acts, the critic decides when to shoot a skill."""

    instance: str = option("r0", "robot id this shooter drives (one shooter per robot)")
    task: str = option("stack3", "task: names the policy and value keys (srv/policy/<task>, srv/value/<task>)")
    skills_instance: str = option("0", "instance of the skills server whose library is shot")
    n_exec: int = option(8, "actions executed from each 16-step chunk before the next decision")
    skill_exec: int = option(4, "actions a skill executes per chunk between the critic's checks")
    tau: float = option(0.0, "value threshold below which a trial is triggered")
    consecutive_ok: int = option(8, "c: non-negative checks of a skill before the judge verifies (16 on Coffee)")
    max_skill_actions: int = option(100, "M: most actions a skill may execute per trial")
    max_retries: int = option(3, "retries per rollout before it is discarded")
    complete_check_every: int = option(0, "ask the judge 'complete?' every N policy chunks (0: only at the end)")
    verify_every: int = option(0, "also ask the judge to verify every N skill actions of a trial; a 'not yet' "
                                  "lets the skill go on (0: only after c checks or M actions, as in the paper)")
    audit: bool = option(False, "record the sim's ground truth beside each judge decision (audits only)")
    model_timeout_s: float = option(10.0, "timeout of a policy / value / skill request")
    judge_timeout_s: float = option(300.0, "timeout of a judge request (a model judge may retry)")
    sim_timeout_s: float = option(10.0, "timeout of a sim request")

    def __post_init__(self) -> None:
        super().__post_init__()
        check_segment(self.task, "task")
        self.params()  # validates the loop parameters
        for name in ("model_timeout_s", "judge_timeout_s", "sim_timeout_s"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive")

    def params(self, shoot: bool = True) -> ShootingParams:
        return ShootingParams(n_exec=self.n_exec, skill_exec=self.skill_exec, tau=self.tau,
                              consecutive_ok=self.consecutive_ok,
                              max_skill_actions=self.max_skill_actions, max_retries=self.max_retries,
                              shoot=shoot, complete_check_every=self.complete_check_every,
                              verify_every=self.verify_every, audit=self.audit)
