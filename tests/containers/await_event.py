"""Block until a robot's episode-event stream carries an event of a kind (the suite's "mid-run" cue).

    python /work/await_event.py --connect tcp/router:7447 --run-id R --robot r0 --kind episode_start

Prints ``{"ready": true}`` once subscribed, then exits 0 when the event arrives (printing it as one
JSON line), 1 after ``--timeout`` seconds.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading

from shared.bus import Bus, BusConfig
from shared.messages import EpisodeEvent


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--connect", default="tcp/router:7447", help="router endpoint")
    parser.add_argument("--run-id", default="default")
    parser.add_argument("--robot", default="r0")
    parser.add_argument("--kind", default="episode_start", help="event kind to wait for")
    parser.add_argument("--timeout", type=float, default=120.0)
    args = parser.parse_args(argv)
    seen: list[EpisodeEvent] = []
    arrived = threading.Event()

    def on_event(event: EpisodeEvent) -> None:
        if event.kind == args.kind and not arrived.is_set():
            seen.append(event)
            arrived.set()

    with Bus(BusConfig(mode="client", connect=(args.connect,)), args.run_id) as bus:
        bus.on_message(bus.keys.events(args.robot), EpisodeEvent, on_event)
        print(json.dumps({"ready": True}), flush=True)  # subscribed: the caller may start the job now
        if not arrived.wait(args.timeout):
            print(json.dumps({"ok": False, "error": f"no {args.kind} on {args.robot} within {args.timeout:.0f} s"}))
            return 1
    event = seen[0]
    print(json.dumps({"ok": True, "kind": event.kind, "episode": event.episode, "step": event.step}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
