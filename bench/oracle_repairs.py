"""What the skills and the hand-back cost an update: a round again, with perfect skills and a prompt hand-back.

``python bench/oracle_repairs.py RUN_DIR [--round 0] [--train-seeds 0,1,2] [--arms 0,1,2,3] [--chain K] [--keep DIR]``

``RUN_DIR`` is the output of a ``skillshot improve`` run (its ``state.json`` names the checkpoints and
settings). Round k's shooting rollouts are run again in this process on the same seeds, with the policy
that collected them, the sim-truth judge and the shooter's parameters, changing one or two things (``ARMS``):

* the skills: the run's learned library, or every trial played by its stage's scripted expert
  (:class:`sim.experts.oracle.ExpertSkills`, which reads the sim);
* the hand-back: the run's value model checks a skill's chunks and the judge verifies after c = 8
  non-negative checks or M actions, or the check is the sim's truth (non-negative once the trial's stage
  holds, c = ``--handback-c``), so the judge is asked as soon as the stage is done.

Each row's rollouts are recorded and retained as the loop retains them (accepted repair segments of
complete rollouts); the collecting policy is fine-tuned on D_0 u R_0..R_k exactly as the round's update
was, once per training seed, and evaluated unaided on the run's evaluation seeds.

With ``--chain K`` each chosen arm instead runs K rounds in a row from round k, each collected by the
previous round's update (one training seed): the loop itself with an oracle in it, to see where the
rounds lead.

Read it as bounds. If perfect skills lift the update, better skills are where the gain is; if only a
prompt hand-back does, the repairs' idle tails (a skill holding still until the value model is content)
are what the policy learns to stop from; if neither, the learner limits the loop.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("MUJOCO_GL", "egl")

ROBOT = "r0"


class _StagesHeld:
    """Which stages held in each of the robot's last few observations (a ``SimRobot`` observation sink)."""

    def __init__(self, env: Any):
        self.env = env
        # id(observation.state) -> (that state, the predicates): the critic scores a skill chunk while the
        # robot executes it, so the next observation may already be in
        self.noted: collections.OrderedDict[int, tuple[Any, list[bool]]] = collections.OrderedDict()

    def __call__(self, observation: Any) -> None:
        self.noted[id(observation.state)] = observation.state, list(self.env.monitor.predicates)
        while len(self.noted) > 8:
            self.noted.popitem(last=False)

    def of(self, state: Any) -> list[bool] | None:
        entry = self.noted.get(id(state))
        return entry[1] if entry is not None and entry[0] is state else None


class _TruthAtHandback:
    """The value model on the policy's chunks; on a skill's, the sim's truth: non-negative once its stage holds.

    So with c = 1-2 the judge verifies as soon as the stage is done, instead of after c checks of the value
    model (which on these runs rarely gives them, and the trial runs to its M actions)."""

    def __init__(self, model: Any, stages_held: _StagesHeld):
        self.model, self.stages_held = model, stages_held
        self.trial_stage: int | None = None

    def on_event(self, kind: str, data: dict[str, Any]) -> None:
        if kind == "skill_start":
            self.trial_stage = int(data["stage"])
        elif kind in ("handback", "episode_start", "discard"):  # a rollout can end inside a trial
            self.trial_stage = None

    def value(self, obs: dict[str, Any], chunk: np.ndarray) -> float:
        if self.trial_stage is None:
            return self.model.value(obs, chunk)
        held = self.stages_held.of(obs["state"])
        if held is None:
            raise RuntimeError("a skill chunk was scored on an observation the robot did not return last")
        return 0.5 if held[self.trial_stage] else -0.5


def collect(state: dict[str, Any], round_index: int, policy_path: str, out: Path, rollouts: int, skills_kind: str,
            handback: str, handback_c: int) -> list[dict]:
    """Round ``round_index``'s shooting rollouts (its seeds) by ``policy_path`` in this process, recorded under
    ``out``.

    ``skills_kind``: ``learned`` (the run's library) or ``expert`` (:class:`sim.experts.oracle.ExpertSkills`);
    ``handback``: ``value`` (the run's value model checks the skill, c as the run) or ``truth``
    (:class:`_TruthAtHandback`, c = ``handback_c``)."""
    from tqdm import tqdm

    from bench.improve import local_loop
    from services.improve.config import ImproveConfig
    from services.learning import load_checkpoint
    from services.recorder.service import Recorder
    from services.sim.robot import SimRobot
    from shared.messages import EpisodeEvent
    from sim.env import Env
    from sim.experts.oracle import ExpertSkills

    cfg = ImproveConfig.from_recorded(state["config"], out=str(out))
    env = Env(cfg.task, cameras=())
    recorder = Recorder(out, fps=int(round(1 / env.control_dt)), end_timeout_s=5.0)
    stages_held = _StagesHeld(env)
    robot = SimRobot(ROBOT, env, on_frame=recorder.handle, on_observation=stages_held)
    horizon = load_checkpoint(policy_path, kind="policy").config.horizon
    experts = ExpertSkills(env, horizon=horizon) if skills_kind == "expert" else None
    critic = None
    if handback == "truth":
        critic = _TruthAtHandback(load_checkpoint(state["phases"]["value"]["path"], kind="value"), stages_held)

    def emit(kind: str, episode: int, step: int, data: dict[str, Any]) -> None:
        if kind == "skill_start" and experts is not None:
            experts.start_trial()
        if critic is not None:
            critic.on_event(kind, data)
        recorder.handle(EpisodeEvent(robot_id=ROBOT, episode=episode, step=step, kind=kind, data=data))

    params = cfg.shooting(consecutive_ok=handback_c) if handback == "truth" else cfg.shooting()
    loop = local_loop(env, state["phases"], params, emit, policy_path=policy_path, robot=robot, critic=critic,
                      skills=experts, policy_noise_scale=cfg.n_policy_noise_scale)
    results = []
    try:
        for seed in tqdm(cfg.seeds("collect", rollouts, round_index), desc=f"{skills_kind} skills, {handback} "
                         "hand-back", unit="ep"):
            results.append(loop.run(seed, round_index=round_index, dataset=f"round-{round_index}").summary())
    finally:
        recorder.close()
        env.close()
    return results


def _collecting_policy(state: dict[str, Any], round_index: int) -> str:
    """The checkpoint that collected round ``round_index`` (and is the parent of its update)."""
    return state["phases"]["policy0"]["path"] if round_index == 0 else state["rounds"][round_index - 1]["update"]["path"]


def update_and_evaluate(state: dict[str, Any], parent: str, repairs: list[str], seed: int,
                        out: Path) -> tuple[str, dict[str, Any]]:
    """A round's fine-tune of ``parent`` (the loop's steps, lr, warm-up) on D_0 + ``repairs``, then unaided
    evaluation: (the new checkpoint's path, the evaluation)."""
    from services.improve.config import ImproveConfig
    from services.learning import load_checkpoint
    from services.serving.noise import EpisodeNoise
    from services.shooter.evaluate import evaluate
    from services.sim.robot import SimRobot
    from services.trainer.data import DataPart
    from services.trainer.jobs import TrainJob, run
    from sim.env import Env

    cfg = ImproveConfig.from_recorded(state["config"])
    phases = state["phases"]
    parts = (DataPart(phases["demos"]["path"]), *(DataPart(path, take="repairs") for path in repairs))
    job = TrainJob(kind="policy", data=parts, out=str(out), parent=parent,
                   train=cfg.update_training(seed=seed, progress=True))
    result = run(job)
    import torch

    torch.set_num_threads(1)
    env = Env(cfg.task, cameras=())
    try:
        policy = EpisodeNoise(load_checkpoint(str(result.checkpoint_path), kind="policy"), cfg.n_policy_noise_scale)
        evaluation = evaluate(SimRobot(ROBOT, env), policy, env.task.instruction, cfg.seeds("eval", cfg.n_eval))
    finally:
        env.close()
    return str(result.checkpoint_path), evaluation.as_dict()


def _ci(estimate: dict[str, Any]) -> str:
    low, high = estimate["ci95"]
    return f"{estimate['mean']:.2f} [{low:.2f}, {high:.2f}]"


ARMS = {  # name -> (skills, hand-back); "run" = the run's own round data, not collected again
    "learned skills, value-model hand-back (the run's round)": ("learned", "run"),
    "learned skills, hand-back when the stage holds": ("learned", "truth"),
    "experts as skills, value-model hand-back": ("expert", "value"),
    "experts as skills, hand-back when the stage holds": ("expert", "truth"),
}


def _recorded(state: dict[str, Any], rounds: range) -> list[str]:
    """The datasets the run's rounds recorded (one per robot; a run before several robots: one)."""
    collected = [state["rounds"][j]["collect"] for j in rounds]
    paths = [p for c in collected for p in (c["datasets"] if "datasets" in c else [c["dataset"]])]
    return [p for p in paths if (Path(p) / "meta" / "info.json").exists()]  # all discarded: no dataset


def _first_update(state: dict[str, Any], args: argparse.Namespace, name: str, index: int, root: Path,
                  seeds: list[int]) -> tuple[list[dict], list[dict]]:
    """One row: round ``args.round`` collected (or the run's own), then its update once per training seed."""
    skills_kind, handback = ARMS[name]
    earlier = _recorded(state, range(args.round))
    parent = _collecting_policy(state, args.round)
    if handback == "run":
        rollouts = state["rounds"][args.round]["collect"]["rollouts"]
        data = _recorded(state, range(args.round, args.round + 1))
    else:
        out = root / f"arm-{index}"
        rollouts = collect(state, args.round, parent, out / "datasets", args.rollouts, skills_kind, handback,
                           args.handback_c)
        data = [str(out / "datasets" / f"round-{args.round}" / ROBOT)]
    return rollouts, [update_and_evaluate(state, parent, [*earlier, *data], seed, root / "checkpoints")[1]
                      for seed in seeds]


def _chain(state: dict[str, Any], args: argparse.Namespace, name: str, index: int, root: Path,
           seed: int) -> list[tuple[list[dict], dict]]:
    """``args.chain`` rounds from round ``args.round`` on, each collected by the previous one's update:
    [(rollouts, evaluation)] per round."""
    skills_kind, handback = ARMS[name]
    data = _recorded(state, range(args.round))
    policy, out = _collecting_policy(state, args.round), root / f"chain-{index}"
    rounds = []
    for k in range(args.round, args.round + args.chain):
        rollouts = collect(state, k, policy, out / "datasets", args.rollouts, skills_kind, handback, args.handback_c)
        data.append(str(out / "datasets" / f"round-{k}" / ROBOT))
        policy, evaluation = update_and_evaluate(state, policy, data, seed, out / "checkpoints")
        rounds.append((rollouts, evaluation))
    return rounds


def _statuses(rollouts: list[dict]) -> str:
    return " / ".join(str(sum(r["status"] == s for r in rollouts)) for s in ("complete", "incomplete", "discarded"))


def main(argv: list[str] | None = None) -> int:
    from services.improve.report import retained_counts

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--round", type=int, default=0, help="the round to run again (its collecting policy)")
    parser.add_argument("--train-seeds", default="0,1,2", help="fine-tune seeds, comma-separated")
    parser.add_argument("--rollouts", type=int, default=0, help="shooting rollouts (0: the run's own number)")
    parser.add_argument("--arms", default=",".join(str(i) for i in range(len(ARMS))),
                        help="which rows to run (0-based, comma-separated): " + "; ".join(
                            f"{i}: {name}" for i, name in enumerate(ARMS)))
    parser.add_argument("--handback-c", type=int, default=2, help="c of the hand-back-when-the-stage-holds arms")
    parser.add_argument("--chain", type=int, default=0,
                        help="instead of one update per seed: this many rounds in a row, each collected by the "
                             "previous update (the first training seed; the run's own arm is left out)")
    parser.add_argument("--keep", type=Path, help="keep the arms' datasets and checkpoints here")
    args = parser.parse_args(argv)
    state = json.loads((args.run_dir / "state.json").read_text())
    needed = args.round if args.chain else args.round + 1  # a chain needs only the collecting policy
    if len(state["rounds"]) < needed:
        parser.error(f"{args.run_dir} has {len(state['rounds'])} round(s); round {needed - 1} was not run")
    args.rollouts = args.rollouts or state["config"]["rollouts"]
    seeds = [int(s) for s in args.train_seeds.split(",") if s]
    names = [list(ARMS)[int(i)] for i in args.arms.split(",") if i]
    if args.chain:
        names = [n for n in names if ARMS[n][1] != "run"]
    task = state["config"]["task"]
    before = state["phases"]["eval0"] if args.round == 0 else state["rounds"][args.round - 1]["eval"]
    heading = (f"({args.rollouts} shooting rollouts per round; before: success {_ci(before['success'])}, "
               f"progress {before['progress']['mean']:.2f})")
    with tempfile.TemporaryDirectory(prefix="oracle-repairs-") as tmp:
        root = args.keep or Path(tmp)
        if args.chain:
            chains = {name: _chain(state, args, name, i, root, seeds[0]) for i, name in enumerate(names)}
        else:
            rows = {name: _first_update(state, args, name, i, root, seeds) for i, name in enumerate(names)}
    if args.chain:
        print(f"\n## {task}, rounds {args.round}-{args.round + args.chain - 1} in a row, training seed {seeds[0]} "
              + heading + "\n")
        print("| skills, hand-back | round | complete / incomplete / discarded | repairs retained (segments, frames) "
              "| success after the update | progress |")
        print("|---|---:|---|---|---|---:|")
        for name, rounds in chains.items():
            for k, (rollouts, evaluation) in enumerate(rounds, start=args.round):
                segments, frames = retained_counts(rollouts)
                print(f"| {name} | {k} | {_statuses(rollouts)} | {segments}, {frames:,} | "
                      f"{_ci(evaluation['success'])} | {evaluation['progress']['mean']:.2f} |")
        return 0
    print(f"\n## {task}, round {args.round}'s update from repairs of learned and of perfect skills " + heading + "\n")
    print("| skills, hand-back | complete / incomplete / discarded | repairs retained (segments, frames) | "
          "median actions per accepted repair | " + " | ".join(f"success, train seed {s}" for s in seeds)
          + " | mean success | mean progress |")
    print("|---|---|---|---:|" + "---|" * len(seeds) + "---:|---:|")
    for name, (rollouts, evaluations) in rows.items():
        segments, frames = retained_counts(rollouts)
        lengths = [s["end"] - s["start"] for r in rollouts for s in r["segments"] if s["accepted"]]
        cells = " | ".join(_ci(e["success"]) for e in evaluations)
        print(f"| {name} | {_statuses(rollouts)} | {segments}, {frames:,} | "
              f"{np.median(lengths) if lengths else 0:.0f} | {cells} | "
              f"{np.mean([e['success']['mean'] for e in evaluations]):.2f} | "
              f"{np.mean([e['progress']['mean'] for e in evaluations]):.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
