"""One job on several robots: deal its seeds out, run the shares side by side, merge the replies.

Every robot is a sim + shooter pair serving ``srv/shooter/<robot>/<op>``; the model servers,
judge and recorder are shared (the servers batch the robots' concurrent requests). A merged
reply reads as if one robot had run every seed, in the job's seed order, so the report, the
audit and a resumed run do not care how many robots collected a round.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor, wait
from typing import Any, NamedTuple

from services.shooter.evaluate import EpisodeOutcome, summarize
from shared.messages import Command, Reply
from shared.services import ROBOT_SERVICES

ROBOTS_POLL_S = 0.2  # how often a run asks again which of its robot services are live


def deal(seeds: Sequence[int], robots: Sequence[str]) -> dict[str, list[int]]:
    """Robot i takes seeds i, i + n, i + 2n, ...: the shares differ by one at most, and neighbouring
    seeds (often of similar length) run side by side. A robot left without a seed is not listed."""
    if not robots:
        raise ValueError("no robots to deal seeds to")
    shares = {robot: list(seeds[i::len(robots)]) for i, robot in enumerate(robots)}
    return {robot: share for robot, share in shares.items() if share}


def missing_robot_services(alive: Callable[[float], Sequence[tuple[str, str]]], robots: Sequence[str],
                           timeout: float) -> list[str]:
    """``role/robot`` for each sim and shooter of ``robots`` not live by ``timeout`` s, asking ``alive(timeout)``
    again until then: one liveliness query just after a stack came up may miss a service its launcher saw live."""
    deadline = time.monotonic() + timeout
    while True:
        live = set(alive(min(1.0, max(0.1, deadline - time.monotonic()))))
        missing = [f"{role}/{robot}" for robot in robots for role in ROBOT_SERVICES if (role, robot) not in live]
        if not missing or time.monotonic() >= deadline:
            return missing
        time.sleep(ROBOTS_POLL_S)


class RobotReply(NamedTuple):
    data: dict[str, Any]  # the robot's reply to its share of the job
    wall_s: float  # how long the robot took for it


def on_robots(command: Command, clients: Mapping[str, Callable[[Command], Reply]],
              robots: Sequence[str]) -> dict[str, RobotReply]:
    """``command`` with its ``args.seeds`` dealt between ``robots``, each share sent to that robot's
    client at once. A robot that fails fails the job (its error is raised after the other robots'
    shares finish, so none is left running unseen). One robot's share runs on the caller's thread;
    an interrupt (Ctrl-C) while several run is raised at once, without waiting for their replies:
    the caller closes the bus and stops the stack, which ends the calls still waiting."""
    def run(robot: str, share: list[int]) -> RobotReply:
        started = time.monotonic()
        data = clients[robot](Command(name=command.name, args={**command.args, "seeds": share})).data
        return RobotReply(data, time.monotonic() - started)

    shares = deal(command.args["seeds"], robots)
    if len(shares) == 1:
        return {robot: run(robot, share) for robot, share in shares.items()}
    pool = ThreadPoolExecutor(max_workers=len(shares), thread_name_prefix="robot")
    try:
        futures = {robot: pool.submit(run, robot, share) for robot, share in shares.items()}
        wait(futures.values())
    finally:
        pool.shutdown(wait=False, cancel_futures=True)
    errors = [f.exception() for f in futures.values() if f.exception() is not None]
    if errors:
        raise errors[0]
    return {robot: future.result() for robot, future in futures.items()}


def _in_seed_order(seeds: Sequence[int], items: list[dict[str, Any]], what: str) -> list[dict[str, Any]]:
    by_seed = {int(item["seed"]): item for item in items}
    missing = [s for s in seeds if s not in by_seed]
    if missing or len(items) != len(seeds):
        raise ValueError(f"the robots' {what} do not cover the job's seeds: {len(items)} for {len(seeds)} seeds, "
                         f"missing {missing[:5]}")
    return [by_seed[s] for s in seeds]


def merge_collected(seeds: Sequence[int], replies: Mapping[str, RobotReply]) -> dict[str, Any]:
    """The robots' ``collect`` replies as one: every rollout summary in seed order, tagged with its robot,
    and the closed-loop control rate (executed actions per second of one robot, the mean over robots)."""
    rollouts = [{**r, "robot": robot} for robot, reply in replies.items() for r in reply.data["rollouts"]]
    rates = [sum(r["steps"] for r in reply.data["rollouts"]) / reply.wall_s for reply in replies.values()
             if reply.wall_s > 0]
    return {"rollouts": _in_seed_order(seeds, rollouts, "rollouts"),
            "control_hz": round(sum(rates) / len(rates), 1) if rates else None}


def merge_evaluations(seeds: Sequence[int], replies: Mapping[str, RobotReply]) -> dict[str, Any]:
    """The robots' ``evaluate`` replies as one evaluation: the estimates (bootstrap CIs) are recomputed
    over every episode, each episode tagged with its robot. The robots must have evaluated one checkpoint."""
    replies = {robot: reply.data for robot, reply in replies.items()}
    checkpoints = {data.get("checkpoint") for data in replies.values()}
    if len(checkpoints) != 1:
        raise ValueError(f"the robots evaluated different checkpoints {sorted(map(str, checkpoints))}: the policy "
                         f"server reloaded during the evaluation")
    episodes = _in_seed_order(seeds, [{**e, "robot": robot} for robot, data in replies.items()
                                      for e in data["episodes"]], "episodes")
    merged = summarize([EpisodeOutcome.from_dict(e) for e in episodes]).as_dict()
    return {**merged, "episodes": episodes, "checkpoint": checkpoints.pop()}
