"""A short lock-step job against a running stack: the shooter's part, until the shooter service exists.

Run inside the skillshot image on the stack's network (tests/containers/run.sh does):

    python /work/shoot_once.py --connect tcp/router:7447 --robot r0 --episodes 2 --steps 16

For each episode it resets the sim (``shared.robot.RemoteRobot``), publishes ``episode_start``,
steps the scripted expert's actions in chunks, publishes ``episode_end`` (the protocol of
``services/recorder/episodes.py``), then asks the recorder to flush and checks that every
episode was committed. Prints one JSON line with the result; exit 1 on any failure.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from shared.bus import Bus, BusConfig
from shared.messages import Command, EpisodeEvent, Reply
from shared.robot import RemoteRobot


def expert_actions(task: str, seed: int, limit: int) -> np.ndarray:
    """The scripted expert's first ``limit`` actions (state-only env, no rendering)."""
    from sim.env import Env
    from sim.experts.rollout import run_task_demo

    actions: list[np.ndarray] = []
    run_task_demo(Env(task, cameras=()), seed, on_frame=lambda obs, action, stage: actions.append(action))
    out = np.asarray(actions[:limit], np.float32)
    if len(out) < limit:  # expert finished early: hold the last action
        out = np.concatenate([out, np.repeat(out[-1:], limit - len(out), axis=0)])
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--connect", default="tcp/router:7447", help="router endpoint")
    parser.add_argument("--run-id", default="default")
    parser.add_argument("--robot", default="r0", help="sim instance (robot id) to drive")
    parser.add_argument("--recorder", default="0", help="recorder instance")
    parser.add_argument("--task", default="stack3", help="task of the sim (for the expert's actions)")
    parser.add_argument("--dataset", default="containers", help="dataset name the episodes go to")
    parser.add_argument("--episodes", type=int, default=2)
    parser.add_argument("--steps", type=int, default=16, help="steps per episode")
    parser.add_argument("--chunk", type=int, default=8, help="actions per step request")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--wait", type=float, default=30.0, help="seconds to wait for the sim to answer")
    parser.add_argument("--flush-timeout", type=float, default=45.0, help="seconds the recorder may take to flush")
    parser.add_argument("--allow-unrecorded", action="store_true",
                        help="succeed once the sim ran every step, recorded or not (reports what was recorded)")
    args = parser.parse_args(argv)

    started = time.monotonic()
    actions = expert_actions(args.task, args.seed, args.steps)
    with Bus(BusConfig(mode="client", connect=(args.connect,)), args.run_id) as bus:
        robot = RemoteRobot(bus, args.robot, timeout=30.0)
        if not robot.wait_available(args.wait):
            print(json.dumps({"ok": False, "error": f"sim {args.robot} not reachable via {args.connect}"}))
            return 1
        recorder = lambda op, timeout=20.0: bus.client(  # noqa: E731
            bus.keys.service_op("recorder", args.recorder, op), Reply, "recorder", timeout=timeout)
        before = recorder("stats").call(Command(name="stats")).data["robots"].get(args.robot, {}).get("committed", 0)
        events = bus.publisher(bus.keys.events(args.robot), lossless=True)
        time.sleep(0.5)  # let the publisher's declaration reach the router before the first event

        def emit(episode: int, event_kind: str, step: int = 0, **data) -> None:
            events.put(EpisodeEvent(robot_id=args.robot, episode=episode, step=step, kind=event_kind, data=data))

        episodes = []
        for n in range(args.episodes):
            ep = robot.reset(seed=args.seed + n).observation.episode
            emit(ep, "episode_start", task=f"{args.task} (container test)", kind="eval", dataset=args.dataset)
            result = None
            for start in range(0, args.steps, args.chunk):
                result = robot.step(actions[start:start + args.chunk], source="policy")
            emit(ep, "episode_end", step=args.steps, frames=args.steps,
                 outcome={"success": False, "done": bool(result is not None and result.done)})
            episodes.append(ep)

        flushed = recorder("flush", args.flush_timeout + 15).call(
            Command(name="flush", args={"timeout_s": args.flush_timeout})).data["flushed"]
        stats = recorder("stats").call(Command(name="stats")).data
    robot_stats = stats["robots"].get(args.robot, {})
    committed = robot_stats.get("committed", 0) - before
    recorded = bool(flushed) and committed == args.episodes and not stats.get("dropped")
    ok = recorded or args.allow_unrecorded
    print(json.dumps({"ok": ok, "recorded": recorded, "robot": args.robot, "episodes": episodes, "committed": committed,
                      "flushed": flushed, "dropped": stats.get("dropped"),
                      "seconds": round(time.monotonic() - started, 2)}))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
