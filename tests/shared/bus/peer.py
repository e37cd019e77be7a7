"""A test peer process: serves a policy-like key, publishes streams on request, latches a checkpoint.

Run as ``python tests/shared/bus/peer.py --run-id R --listen tcp/127.0.0.1:P``; prints "ready".
"""

import argparse
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))

from shared.bus import Bus, BusConfig  # noqa: E402
from shared.messages import (  # noqa: E402
    ActionChunk,
    CheckpointAnnouncement,
    Command,
    Observation,
    PolicyRequest,
    Reply,
)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--run-id", required=True)
    parser.add_argument("--listen", default="")
    parser.add_argument("--connect", default="")
    parser.add_argument("--mode", default="peer")
    args = parser.parse_args()
    config = BusConfig(mode=args.mode, listen=(args.listen,) if args.listen else (),
                       connect=(args.connect,) if args.connect else ())
    bus = Bus(config, args.run_id)

    def infer(request: PolicyRequest) -> ActionChunk:
        if request.instruction == "boom":
            raise RuntimeError("kaboom")
        if request.instruction.startswith("sleep:"):
            time.sleep(float(request.instruction.split(":")[1]))
        actions = request.noise if request.noise is not None else np.zeros((16, 7), np.float32)
        return ActionChunk(actions=np.asarray(actions, np.float32), source="policy", checkpoint="c1")

    bus.serve(bus.keys.policy("stack3"), infer, PolicyRequest, "policy", executor=ThreadPoolExecutor(2))
    stream = bus.publisher(bus.keys.obs("r0"), lossless=True, express=False)
    frames = bus.publisher(bus.keys.obs("cam"), lossless=False)

    def publish(command: Command) -> Reply:
        n = int(command.args.get("n", 10))
        target = frames if command.args.get("stream") == "cam" else stream
        if command.args.get("garbage"):
            target._publisher.put(b"\x00garbage")
        cameras = {"front": np.zeros((96, 96, 3), np.uint8)} if command.args.get("camera") else {}
        for i in range(n):
            target.put(Observation(robot_id="r0", step=i, time=i * 0.1, cameras=cameras,
                                   state={"proprio": np.full(3, i, np.float32)}))
        return Reply(data={"sent": n})

    bus.serve(bus.keys.service_op("peer", "0", "publish"), publish, Command, "peer")
    latched = bus.latched_publisher(bus.keys.checkpoint("policy/stack3"))
    latched.put(CheckpointAnnouncement(model="policy/stack3", checkpoint_id="c1", path="/tmp/c1"))

    def announce(command: Command) -> Reply:
        latched.put(CheckpointAnnouncement(model="policy/stack3", checkpoint_id=command.args["id"], path="/tmp/x"))
        return Reply(data={})

    bus.serve(bus.keys.service_op("peer", "0", "announce"), announce, Command, "peer")
    bus.declare_alive("peer", "0")
    print("ready", flush=True)
    threading.Event().wait()


if __name__ == "__main__":
    main()
