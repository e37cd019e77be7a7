"""Rows of bench/learning.py that need the sim.

* Success of BC task policies from 10 to 400 expert demos (20 evaluation rollouts each), each
  skill's success from perturbed starts (20 each), and the value model's trigger accuracy on
  held-out labelled rollouts — the numbers that pick initial policies imperfect like the paper's.
"""

from __future__ import annotations

from pathlib import Path

from services.improve.config import SEED_BASE, ImproveConfig
from services.improve.initial import labelled_rollouts, skill_demos
from services.learning import load_checkpoint
from services.shooter.evaluate import evaluate
from services.shooter.loop import ShootingParams
from services.shooter.metrics import bootstrap
from services.sim.robot import SimRobot
from services.trainer.data import DataPart
from services.trainer.jobs import TrainJob, run
from sim import demos
from sim.env import Env
from sim.experts.perturb import make_stage_start

EVAL_SEEDS = list(range(900_000, 900_020))
DEMO_COUNTS = (10, 25, 50, 100, 200, 400)  # D_0 sizes of the BC rows (the paper's policies start from tens)
SKILL_LIMIT = 100  # M
HOLD_NOTE = "(+ c x skill_exec actions)"


def _train(kind: str, parts, out: Path, steps: int, **job) -> str:
    return str(run(TrainJob(kind=kind, data=tuple(parts), out=str(out), train={
        "steps": steps, "batch_size": 256, "num_threads": 2, "progress": False}, **job)).checkpoint_path)


def skill_success(task: str, checkpoint: str, seeds: int = 20,
                  only: tuple[str, ...] = ()) -> dict[str, tuple[object, object]]:
    """Each skill from perturbed / failure starts, executed as the shooter runs it (``skill_exec`` actions
    per chunk): (reached, held) bootstrap estimates. Reached: its stage's predicate within M actions. Held:
    the predicate still true after the skill kept control for another c x skill_exec actions -- the critic's
    c consecutive checks before the judge verifies a repair, which a skill that drifts after finishing fails.
    ``only``: the stages to measure (a library of some skills); empty: every stage of the task.
    """
    library = load_checkpoint(checkpoint, kind="skill")
    params = ShootingParams()
    hold = params.consecutive_ok * params.skill_exec
    env = Env(task, cameras=())
    out = {}
    for index, stage in enumerate(env.task.stages):
        if only and stage.name not in only:
            continue
        skill = library.for_skill(stage.name)
        reached, held = [], []
        for seed in range(800_000, 800_000 + seeds):
            make_stage_start(env, index, seed)
            obs = env.observation()
            executed, first = 0, None
            while executed < (SKILL_LIMIT if first is None else first + hold):
                for action in skill.sample(obs)[:params.skill_exec]:
                    obs, *_ = env.step(action)
                    executed += 1
                if first is None and env.monitor.predicates[index]:
                    first = executed
            reached.append(float(first is not None))
            held.append(float(first is not None and bool(env.monitor.predicates[index])))
        out[stage.name] = (bootstrap(reached), bootstrap(held))
    env.close()
    return out


def _bc_policy(loop_config: ImproveConfig, d0: Path, demos: int, out: Path, steps: int) -> str:
    """A task policy from the first ``demos`` episodes of ``d0``, in the representation the loop trains."""
    return _train("policy", [DataPart(str(d0), episodes=tuple(range(demos)))], out, steps,
                  model=loop_config.policy_model())


def sim_rows(root: Path, steps: int) -> list[str]:
    """Markdown lines: BC success vs demos, skill success, trigger accuracy, for Stack-3 and Drawer."""
    from services.improve.audit import trigger_audit
    from services.improve.report import format_rate

    lines = ["| task | what | N | success [95% CI] | progress |", "|---|---|---|---|---|"]
    for task in ("stack3", "drawer"):
        base = root / task
        d0 = base / f"d0-{max(DEMO_COUNTS)}"
        if not (d0 / "meta" / "info.json").exists():
            demos.main(["--task", task, "--n", str(max(DEMO_COUNTS)), "--out", str(d0), "--cameras", "none"])
        loop_config = ImproveConfig(task=task)
        policies = {}
        for n in DEMO_COUNTS:
            policies[n] = _bc_policy(loop_config, d0, n, base / "ck", steps)
            env = Env(task, cameras=())
            ev = evaluate(SimRobot("r0", env), load_checkpoint(policies[n], kind="policy"), env.task.instruction,
                          EVAL_SEEDS)
            lines.append(f"| {task} | BC policy, {n} demos | 20 | {ev.success} | {ev.progress.mean:.2f} |")
            env.close()
        per_stage = ImproveConfig().skill_demos  # what the improvement loop's skill library is trained on
        library = skill_demos(task, base / "skills", per_stage, SEED_BASE["skill_demos"], ())
        # the loop's library: its layout and, for one model per skill, its steps per member
        skills = _train("skill", [DataPart(str(base / "skills"))], base / "ck",
                        loop_config.skill_steps if loop_config.per_skill else steps, skills=library,
                        per_skill=loop_config.per_skill)
        for name, (reached, held) in skill_success(task, skills).items():
            lines.append(f"| {task} | skill `{name}` from perturbed starts ({per_stage} demos/stage): reached, "
                         f"held {HOLD_NOTE} | 20 | {reached}; held {held} | - |")
        initial = loop_config.n_demos  # the loop's initial policy labels the value model's data
        if initial not in policies:
            policies[initial] = _bc_policy(loop_config, d0, initial, base / "ck", steps)
        n_exec = loop_config.n_policy_exec
        labelled = labelled_rollouts(task, policies[initial], base / "labelled", list(range(200_000, 200_030)), (),
                                     n_exec)
        value = _train("value", [DataPart(str(labelled), episodes=tuple(range(20)))], base / "ck", steps)
        audit = trigger_audit(value, labelled, held_out_from=20, stride=n_exec)
        rates = ", ".join(f"{name.replace('_', ' ')} {format_rate(audit.get(name))}"
                          for name in ("accuracy", "precision", "recall", "failures_caught"))
        lines.append(f"| {task} | value triggers ({initial}-demo policy, 10 held-out rollouts) | {audit.get('chunks')} "
                     f"chunks | {rates} | - |")
    return lines
