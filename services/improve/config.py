"""The experiment's settings: one dataclass, per-task defaults, and the --quick preset."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from services.shooter.loop import ShootingParams
from shared.keys import check_segment
from shared.service import option

# Per task: how many expert demos make an initial policy imperfect the way the paper's are, and the
# paper's evaluation N (30 on Stack-3, 20 elsewhere). The shooter's c comes from the task class.
# Measured (this representation, 3,000 x 256, 20 eval seeds): Stack-3 BC succeeds 0.00 from 10-50 demos
# (progress 0.01-0.09), 0.00-0.10 from 200, 0.10-0.20 from 400 (progress 0.44-0.56); its shooting rollouts
# only complete when the policy gets a stage or two right by itself. Drawer: 0.00 from 10 (the paper's 0/20).
# Stack-3 from the same 400 demos trained longer than 3,000 steps (~18 passes over its 42k frames): 6,000 gave 0.20 /
# 0.56 (success / progress, 20 seeds); means over 3 training seeds, 30 seeds: 3,000 0.06 / 0.35, 8,000 0.19 / 0.50,
# 12,000 0.13 / 0.55 (docs/results/README.md). 8,000 (~2 min here) kept the default run of the time (20
# rollouts, the paper's verify rule) within 20 min: 12.7 min on a quiet machine (docs/results/stack3-8k-default;
# 12,000: 16.1 min, and 21.5 without the fused optimiser).
# Drawer's loop: 80 shooting rollouts per round (the paper collects 21-81 per task) with the judge also asked
# every 4 skill actions. First update, 3 training seeds, paired on the same initial models (docs/results):
# probing every 8, mean success 0.13 from 20 rollouts (verifying only after c checks or M actions, as in the
# paper: 0.00), 0.22 from 40 (0.10), 0.27 from 80 (0.07); from 80, every 4 against every 8 on two R_0 pairs: 0.32
# against 0.27 and 0.32 (0.30 / 0.35 / 0.30) against 0.10. Stack-3 with 80 and 8: 0.17 -> 0.20 -> 0.20 -> 0.17
# -> 0.23, no gain over 20 for 3x the collection time. Stack-3 with 80 and 4, six runs from nothing on three
# training seeds' initial models (docs/results/README.md, "Stack-3: Drawer's loop"): plateau 0.31 and mean of
# the last three evaluations 0.25 on average, against 0.26 / 0.21 for 20 and the paper's rule from the same
# models; +23 to +27 points in two of six. On one robot a run took 20.0-22.6 min here, past the 20; on
# two robots side by side 13.6-16.1 min, so Stack-3 collects on two. On a faster machine (7.7-8.3 min a run) Stack-3
# collects 320 per round: three training seeds' paired runs (docs/results/README.md, "Stack-3: 320 shooting rollouts a
# round") plateaued at 0.53 / 0.57 / 0.60 against 0.57 / 0.43 / 0.47 from 80, progress ahead on every seed, and
# rounds 2-3 averaged 0.51 against 0.39 for the same updates on D_0 alone (80: 0.42); ~14 min from nothing.
# Drawer the same way collects 240: three seeds' first updates 0.65 / 0.90 / 0.10 against 0.60 / 0.65 / 0.15 from
# 80, plateaus 0.70 / 0.95 / 0.65 against 0.60 / 0.90 / 0.40 (docs/results/README.md, "Drawer: 240 shooting
# rollouts a round").
TASK_DEFAULTS: dict[str, dict[str, int]] = {
    "stack3": {"demos": 400, "eval_episodes": 30, "policy_steps": 8_000, "rollouts": 320, "verify_every": 4,
               "robots": 2},
    "drawer": {"demos": 10, "eval_episodes": 20, "rollouts": 240, "verify_every": 4, "policy_hidden_dim": 512,
               "policy_layers": 4},
}
# The chunk servers' sampling temperature (services.serving.server.ChunkServerConfig.noise_scale) per task and
# model: the std of the initial noise of the policy's and the skills' chunks, in collection and evaluation alike.
# Measured (docs/results/README.md, "Sampling temperature"; three training seeds each): the initial policies at 1 /
# 0.3 succeed 0.10-0.23 / 0.30-0.43 on Stack-3 and 0.00 / 0.10-0.20 on Drawer. The default loop with the policy and
# the skills at 0.3 plateaued at 0.50-0.53 on Stack-3 (0.30-0.37 at 1) and 0.35-0.80 on Drawer (0.35-0.60), its
# first update 0.45 / 0.20 / 0.30 (0.15 / 0.10 / 0.30). With the skills left at 1, Stack-3 seed 0 plateaued at 0.47
# (0.53 with both): a repair's executed actions carry the draw's scatter into the policy's data.
TASK_NOISE_SCALES: dict[str, dict[str, float]] = {"stack3": {"policy": 0.3, "skills": 0.3},
                                                  "drawer": {"policy": 0.3, "skills": 0.3}}


def task_noise_scale(task: str, model: str) -> float:
    """The noise scale ``model`` ("policy" or "skills") samples at on ``task`` by default (1 where not set)."""
    return TASK_NOISE_SCALES.get(task, {}).get(model, 1.0)


# What a setting left at its "task's default" value means on a task TASK_DEFAULTS does not set it for.
DEFAULTS_ELSEWHERE: dict[str, int] = {"demos": 10, "policy_steps": 3000, "rollouts": 20, "verify_every": 0,
                                      "policy_exec": 8, "eval_episodes": 20, "robots": 1, "policy_hidden_dim": 256,
                                      "policy_layers": 3}


def task_default(task: str, name: str) -> int:
    """The value of setting ``name`` on ``task`` when a run leaves it to the task (``TASK_DEFAULTS``)."""
    return TASK_DEFAULTS.get(task, {}).get(name, DEFAULTS_ELSEWHERE[name])


# H: the chunk length of every model a run trains (services.learning.ModelConfig.horizon, not imported: torch).
CHUNK_HORIZON = 16
# A round's update warms its learning rate up over this many steps (a fresh model: TrainConfig's default).
UPDATE_WARMUP_STEPS = 50
# The shooter asks the judge "complete?" every this many policy chunks: a rollout the policy has finished
# ends there instead of idling to the time limit (its idle frames would be collected for nothing).
COMPLETE_CHECK_EVERY = 2
# A run recorded before a setting existed ran with this value of it (what the code did then).
SETTINGS_BEFORE_THEY_EXISTED: dict[str, Any] = {"per_skill": False, "skill_hold_steps": 0, "skill_masked_proprio": [],
                                                   "policy_masked_proprio": [], "verify_every": 0,
                                                   "policy_exec": 8, "robots": 1,
                                                   "skill_object_inputs": False, "repair_weight": 1.0,
                                                   "policy_noise_scale": 1.0, "skill_noise_scale": 1.0,
                                                   "policy_hidden_dim": 256, "policy_layers": 3}
# Seed ranges, disjoint by construction: evaluation never sees a demonstration or collection scene.
SEED_BASE = {"demos": 0, "skill_demos": 100_000, "labelled": 200_000, "collect": 300_000, "eval": 900_000}


@dataclasses.dataclass(frozen=True)
class ImproveConfig:
    """One run of the improvement loop on one task."""

    task: str = option("stack3", "registered sim task (stack3, drawer, coffee, sweeping, pick_sponge, sponge_wiping)")
    out: str = option("runs/stack3", "report, datasets, checkpoints and logs go here; re-running resumes from it")
    rounds: int = option(4, "collect -> retain -> update -> evaluate cycles")
    demos: int = option(0, "expert task demos in D_0 (0: the task's default)")
    # Expert skill demos per stage, from perturbed / failure starts. Measured (state config, 3,000 x 256, 20
    # perturbed starts): Stack-3 picks succeed 0.40 / 0.50 with 50 per stage, 0.70 / 0.75 with 100; Drawer
    # place_tape 0.60 with 25, 0.85 with 100. Cost: recording 100 per stage took 75 s (Drawer, 300 demos) and
    # 65 s (Stack-3, 400) on a quiet machine here, ~5 min with this CPU fully contended; the skills' training
    # time is set by skill_steps, not by the number of demos.
    skill_demos: int = option(100, "expert skill demos per stage, from perturbed / failure starts")
    # Measured on Stack-3 (0.015 m, 130 attempted per stage, ~100 kept): from perturbed starts pick_red 0.80 ->
    # 0.55, the others 0.75-0.90 -> 0.70-0.90; repairs from the 400-demo policy's own states (bench/repair_gap.py,
    # 12 rollouts) pick_red 0.25 -> 0.21, pick_blue 0.07 -> 0.13: no gain, so it is off by default.
    skill_action_noise: float = option(0.0, "std (m) of a DART-style drift added to the skill demos' executed "
                                            "position targets while the expert's own actions are recorded (0: none)")
    # The skill's finished state, seen: a place let go of its result less (Stack-3 held 0.55 -> 0.88) and a pick
    # finished its lift (services/learning/README.md).
    skill_hold_steps: int = option(24, "steps of the expert recorded after a skill demo's stage is done")
    labelled_rollouts: int = option(30, "initial-policy rollouts labelled from sim ground truth for the value model")
    rollouts: int = option(0, "shooting rollouts per round (0: the task's default, 320 on Stack-3, 240 on Drawer, 20 "
                                  "elsewhere)")
    # Drawer, 3 seeds x 4 rounds of 20 rollouts paired against 0: 8 gave progress 0.34 against 0.20 and success
    # 0.13 against 0.03; Stack-3: no clear change, more rollouts discarded (docs/results/README.md).
    verify_every: int = option(-1, "the shooter also asks the judge to verify every N skill actions of a trial "
                                   "(-1: the task's default, 4 on Stack-3 and Drawer, 0 elsewhere; 0: only after c "
                                   "non-negative checks or M actions, as in the paper)")
    # Drawer's first update, 3 training seeds each (docs/results/README.md): collected and evaluated at 8, mean
    # success 0.10; the same checkpoints evaluated at 4, 0.23 (the initial policy 0.05 -> 0.00); collected and
    # evaluated at 4, 0.17. Inside the seeds' spread, and the gain is in the evaluation, not in the repairs: 8
    # stays, the paper's chunk boundary for the critic's checks.
    policy_exec: int = option(0, "actions the task policy executes from each 16-action chunk before it is asked "
                                 "again: in the labelled rollouts, the shooting rollouts and every evaluation "
                                 "(0: the task's default, 8)")
    eval_episodes: int = option(0, "unaided evaluation episodes per checkpoint (0: the task's default, 30 on Stack-3, 20 elsewhere)")
    policy_steps: int = option(0, "training steps of the initial policy (0: the task's default, 8,000 on "
                                  "Stack-3, 3,000 elsewhere)")
    # One model per skill (services/learning/skillset.py): Stack-3, 40 perturbed starts each, same demos, 4 x
    # 1,500 steps against one model of 3,000: pick_blue 0.50 -> 0.72 (services/learning/README.md).
    per_skill: bool = option(True, "one model per skill (false: one model conditioned on every skill's description)")
    # Stack-3, 3 seeds x 4 rounds (docs/results): skill repair success 0.29-0.43 -> 0.39-0.52 and twice the repair
    # frames retained per round, but unaided success no higher (mean of the last three 0.25 -> 0.24): off.
    skill_object_inputs: bool = option(False, "each skill reads the state of its stage's objects only (the task's "
                                              "skill_objects; needs per_skill; false: the whole scene)")
    skill_steps: int = option(1500, "training steps of each skill model (of the one model without per_skill)")
    # Stack-3: repairs accepted in 0.27 of skill trials with the width seen, 0.41-0.44 without
    # (services.trainer.jobs.SKILL_MASKED_PROPRIO).
    skill_masked_proprio: tuple[str, ...] = option(("width",), "proprio features the skills read as zero "
                                                               "(names of sim.spec.PROPRIO_NAMES; empty: none)")
    policy_masked_proprio: tuple[str, ...] = option((), "proprio features the task policy reads as zero "
                                                        "(names of sim.spec.PROPRIO_NAMES; empty: none)")
    value_steps: int = option(2000, "training steps of the value model")
    finetune_steps: int = option(1500, "steps of each round's fine-tune from the previous checkpoint")
    # Sirius-style source weights: D_0 stays 1. Offline on Stack-3 (docs/results, "Weighting the repairs"), 10 and
    # 40 moved unaided success no more than 1 did.
    repair_weight: float = option(1.0, "how much more often a round's update draws a retained repair window than a "
                                       "D_0 window (1: the plain union D_0 u R_0 ... R_k)")
    # Below a fresh model's: a fine-tune adjusts the policy, it does not relearn it.
    finetune_lr: float = option(1e-3, "learning rate of each round's fine-tune")
    batch_size: int = option(256, "training batch size (windows per step)")
    # "state" gives the models object poses: a documented robomimic-style stand-in for cameras.
    obs_mode: str = option("state", "observations the models see: state, rgb or rgb+state")
    # The task policy in the skills' representation (TCP-relative chunks, gripper-relative objects, yaw
    # sin/cos). Drawer, default run: unaided 0.00 -> 0.35 over 4 rounds with it, 0.10 -> 0.20 without
    # (docs/results): an absolute-target policy does not learn from its retained repairs.
    policy_relative: bool = option(True, "task policy in the skills' representation (TCP-relative chunks and objects)")
    # Measured (docs/results/README.md, "Drawer: a wider task policy"; three training seeds, each pair from the same
    # demos and skills): Drawer's first update 0.60 / 0.65 / 0.15 at 4 x 512 against 0.30 / 0.30 / 0.10 at 3 x 256,
    # plateaus 0.60 / 0.90 / 0.40 against 0.45 / 0.45 / 0.40; the same updates on D_0 alone from the 4 x 512 policy
    # 0.10 after one. Stack-3 (400 demos, seed 0): 4 x 512 starts higher (0.47 in-process against 0.33), but its loop
    # stays at 0.47 (the same updates on D_0 alone 0.40-0.43) for twice the training time, so 3 x 256 there.
    policy_hidden_dim: int = option(0, "width of the task policy's hidden layers, its flow head and state encoder "
                                       "(0: the task's default, 512 on Drawer, 256 elsewhere)")
    policy_layers: int = option(0, "hidden layers of the task policy's flow head (0: the task's default, 4 on "
                                   "Drawer, 3 elsewhere)")
    policy_noise_scale: float = option(-1.0, "std of the task policy's initial noise in every rollout and evaluation "
                                             "(-1: the task's default, 0.3 on Stack-3 and Drawer, 1 elsewhere; 1: the "
                                             "standard normal it was trained from; 0: deterministic)")
    skill_noise_scale: float = option(-1.0, "std of the skills' initial noise (-1: the task's default, 0.3 on "
                                            "Stack-3 and Drawer, 1 elsewhere)")
    judge: str = option("sim-truth", "judge backend: sim-truth, openai or gemini")
    seed: int = option(0, "training seed (the data's seed ranges are fixed: SEED_BASE)")
    port: int = option(0, "router port of the stack this run starts (0: pick a free one)")
    # Stack-3 on this 2-core machine, 80 rollouts per round: collection 88 s against 137 s a round and an
    # evaluation 19 s against 35 s of wall time (one robot; the model servers batch both robots' requests).
    # A run repeats to the bit with any number of robots (each episode's noise from a stream of its seed,
    # batches at a fixed size: services/serving/noise.py); one robot and two differ only by a batch of one
    # rounding differently from a padded batch of two.
    robots: int = option(0, "robots (sim + shooter pairs) that collect and evaluate side by side, each round's "
                            "seeds dealt between them (0: the task's default, 2 on Stack-3, 1 elsewhere; with "
                            "--connect, every robot of the running stack)")
    threads: int = option(2, "CPU cores the run's own work uses: torch threads for training, processes for the "
                             "expert demos (the demos are the same whatever the number)")

    def __post_init__(self) -> None:
        from sim.registry import TASKS

        if self.task not in TASKS:
            raise ValueError(f"unknown task {self.task!r}; registered: {sorted(TASKS)}")
        check_segment(self.task, "task")
        for name in ("rounds", "skill_demos", "labelled_rollouts", "skill_steps",
                     "value_steps", "finetune_steps", "batch_size", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.skill_object_inputs and not self.per_skill:
            raise ValueError("skill_object_inputs needs per_skill: one model for every skill reads one set of inputs")
        if self.verify_every < -1:
            raise ValueError(f"verify_every must be >= 0, or -1 for the task's default, got {self.verify_every}")
        if self.skill_hold_steps < 0:
            raise ValueError(f"skill_hold_steps must be >= 0, got {self.skill_hold_steps}")
        if not 0 <= self.skill_action_noise < 0.1:
            raise ValueError(f"skill_action_noise must be in [0, 0.1) m, got {self.skill_action_noise}")
        if not self.repair_weight > 0:
            raise ValueError(f"repair_weight must be positive, got {self.repair_weight}")
        for name in ("policy_noise_scale", "skill_noise_scale"):
            if not (getattr(self, name) == -1.0 or 0.0 <= getattr(self, name) <= 1.0):
                raise ValueError(f"{name} must be in [0, 1], or -1 for the task's default, got {getattr(self, name)}")
        if not self.finetune_lr > 0:
            raise ValueError(f"finetune_lr must be positive, got {self.finetune_lr}")
        if min(self.demos, self.eval_episodes, self.policy_steps, self.rollouts, self.policy_exec, self.robots) < 0:
            raise ValueError("demos, eval_episodes, policy_steps, rollouts, policy_exec and robots must be >= 0 "
                             "(0 = the task's default)")
        if min(self.policy_hidden_dim, self.policy_layers) < 0:
            raise ValueError("policy_hidden_dim and policy_layers must be >= 0 (0 = the task's default)")
        if self.n_policy_exec > CHUNK_HORIZON:
            raise ValueError(f"policy_exec must be at most a chunk's {CHUNK_HORIZON} actions, got {self.policy_exec}")
        from sim.spec import PROPRIO_NAMES

        for name in ("skill_masked_proprio", "policy_masked_proprio"):
            unknown = sorted(set(getattr(self, name)) - set(PROPRIO_NAMES))
            if unknown:
                raise ValueError(f"{name}: unknown proprio features {unknown}; known: {list(PROPRIO_NAMES)}")
        if self.obs_mode not in ("state", "rgb", "rgb+state"):
            raise ValueError(f"obs_mode {self.obs_mode!r} must be state, rgb or rgb+state")

    @classmethod
    def from_recorded(cls, recorded: dict[str, Any], **changes: Any) -> ImproveConfig:
        """The config a run directory's ``state.json`` recorded (``changes`` replace fields), a setting the
        run predates taken as the code ran then, not as today's default."""
        return cls(**{**SETTINGS_BEFORE_THEY_EXISTED, **recorded, **changes})

    def policy_model(self) -> dict[str, Any]:
        """Model-config fields of the task policy's training job (the trainer adds the data's dimensions)."""
        model: dict[str, Any] = {"obs_mode": self.obs_mode, "hidden_dim": self.n_policy_hidden_dim,
                                 "num_layers": self.n_policy_layers}
        if self.policy_masked_proprio:
            model["masked_proprio"] = list(self.policy_masked_proprio)
        return {**model, "relative_actions": True, "yaw_features": True} if self.policy_relative else model

    def training(self, steps: int, **extra: Any) -> dict[str, Any]:
        """TrainConfig fields of one of the run's training jobs (``extra`` overrides or adds fields)."""
        return {"steps": steps, "batch_size": self.batch_size, "seed": self.seed, "num_threads": self.threads,
                "progress": False, **extra}

    def skill_inputs(self, library: dict[str, str]) -> dict[str, tuple[str, ...]]:
        """The skills job's ``skill_inputs``: each skill of ``library`` the task names in its ``skill_objects``."""
        from sim.registry import TASKS

        objects = TASKS[self.task].skill_objects if self.skill_object_inputs else {}
        return {name: objects[name] for name in library if name in objects}

    def update_training(self, **extra: Any) -> dict[str, Any]:
        """TrainConfig fields of a round's update: the fine-tune of the previous checkpoint."""
        return self.training(self.finetune_steps, lr=self.finetune_lr, warmup_steps=UPDATE_WARMUP_STEPS, **extra)

    @property
    def n_demos(self) -> int:
        return self.demos or self._task_default("demos")

    def recorded(self) -> dict[str, Any]:
        """The settings a run directory keeps (``state.json``): a task default is kept as what it resolved
        to, so a resume under a later default is told that it differs."""
        settings = {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}
        return {**settings, "policy_steps": self.n_policy_steps, "rollouts": self.n_rollouts,  # lists: as state.json
                "verify_every": self.n_verify_every, "policy_exec": self.n_policy_exec,  # gives them back
                "robots": self.n_robots, "policy_noise_scale": self.n_policy_noise_scale,
                "skill_noise_scale": self.n_skill_noise_scale, "policy_hidden_dim": self.n_policy_hidden_dim,
                "policy_layers": self.n_policy_layers}

    @property
    def n_policy_steps(self) -> int:
        return self.policy_steps or self._task_default("policy_steps")

    @property
    def n_policy_hidden_dim(self) -> int:
        return self.policy_hidden_dim or self._task_default("policy_hidden_dim")

    @property
    def n_policy_layers(self) -> int:
        return self.policy_layers or self._task_default("policy_layers")

    @property
    def n_rollouts(self) -> int:
        return self.rollouts or self._task_default("rollouts")

    @property
    def n_verify_every(self) -> int:
        return self._task_default("verify_every") if self.verify_every == -1 else self.verify_every

    @property
    def n_policy_exec(self) -> int:
        return self.policy_exec or self._task_default("policy_exec")

    @property
    def n_policy_noise_scale(self) -> float:
        return self._noise_scale(self.policy_noise_scale, "policy")

    @property
    def n_skill_noise_scale(self) -> float:
        return self._noise_scale(self.skill_noise_scale, "skills")

    def _noise_scale(self, value: float, model: str) -> float:
        """A noise-scale setting as it resolves: -1 is the task's default for ``model``."""
        return task_noise_scale(self.task, model) if value == -1.0 else value

    @property
    def n_eval(self) -> int:
        return self.eval_episodes or self._task_default("eval_episodes")

    def _task_default(self, name: str) -> int:
        """What a setting left at 0 means for this task."""
        return task_default(self.task, name)

    def shooting(self, **overrides: Any) -> ShootingParams:
        """The shooter's loop parameters in this run (``overrides`` replace fields): what ``skillshot improve``
        starts its shooter with, and what a bench that runs the loop in-process uses."""
        fields = {"n_exec": self.n_policy_exec, "consecutive_ok": self.consecutive_ok, "verify_every": self.n_verify_every,
                  "complete_check_every": COMPLETE_CHECK_EVERY, "audit": True}
        return ShootingParams(**{**fields, **overrides})

    @property
    def consecutive_ok(self) -> int:
        """The shooter's c for this task (paper: 8, 16 on Coffee), declared by the task itself."""
        from sim.registry import TASKS

        return int(getattr(TASKS[self.task], "shooter_consecutive_ok", 8))

    @property
    def root(self) -> Path:
        return Path(self.out)

    @property
    def robot_ids(self) -> tuple[str, ...]:
        """The run's robots: the instances of its sim and shooter pairs."""
        from shared.services import robot_ids

        return robot_ids(self.n_robots)

    @property
    def n_robots(self) -> int:
        return self.robots or self._task_default("robots")

    def seeds(self, kind: str, count: int, round_index: int = 0) -> list[int]:
        base = SEED_BASE[kind] + (round_index * 1000 if kind == "collect" else 0)
        return list(range(base, base + count))


QUICK = {"rounds": 2, "demos": 6, "skill_demos": 8, "labelled_rollouts": 10, "rollouts": 6, "eval_episodes": 10,
         "policy_steps": 600, "skill_steps": 200, "value_steps": 400, "finetune_steps": 300, "batch_size": 128}
