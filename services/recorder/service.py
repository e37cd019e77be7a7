"""The recorder service: every robot's frames and episode events of a run, written to datasets.

Datasets live at ``<root>/<run>/<dataset>/<robot>/`` (LeRobot v3, one per robot so concurrent
robots never share an open episode; :meth:`shared.dataset.DatasetReader.merge` reads them
together). ``<dataset>`` comes from the ``episode_start`` event (default ``"default"``).

The control loop is never slowed: Zenoh's callbacks only put messages into a bounded queue
that one writer thread empties. If the queue is full the message is lost *loudly*: an error
is logged, the loss is counted in ``stats`` and the robot's episode is committed marked
``incomplete`` — never silently short.

Queries (``skillshot/<run>/srv/recorder/<instance>/<op>``): ``list`` (committed episodes per
dataset), ``flush`` (wait until everything received is written; args: ``timeout_s``) and
``stats`` (frames written / dropped, queue depth, commit times).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from services.recorder.config import RecorderConfig
from services.recorder.episodes import EpisodeAssembler
from services.recorder.features import features_for_frame
from shared.dataset import DatasetWriter
from shared.keys import check_segment
from shared.messages import Command, EpisodeEvent, Frame, Message, Reply
from shared.service import Service

log = logging.getLogger("skillshot.recorder")
POLL_S = 0.05
EVENT_QUEUE_CAPACITY = 65536


class Recorder:
    """The writer side, independent of the bus: feed it Frames and EpisodeEvents."""

    def __init__(self, root: Path, fps: int, end_timeout_s: float, lossless: bool = False,
                 rerun: str = "off", rerun_url: str = ""):
        self.root = root
        self.fps = fps
        self.end_timeout_s = end_timeout_s
        self.lossless = lossless
        self.rerun, self.rerun_url = rerun, rerun_url
        self.writers: dict[tuple[str, str], DatasetWriter] = {}
        self.assemblers: dict[str, EpisodeAssembler] = {}
        self._recordings: dict[tuple[str, str], Any] = {}
        self._readers: dict[tuple[str, str], Any] = {}  # DatasetReader per dataset, refreshed at each commit
        self._logged: dict[tuple[str, str], int] = {}  # per dataset: episodes below this are in its recording

    def assembler(self, robot_id: str) -> EpisodeAssembler:
        if robot_id not in self.assemblers:
            self.assemblers[robot_id] = EpisodeAssembler(
                robot_id, lambda start, frame: self._writer(start, frame, robot_id), self.end_timeout_s)
        return self.assemblers[robot_id]

    def handle(self, message: Message) -> None:
        if isinstance(message, Frame):
            self.assembler(message.observation.robot_id).on_frame(message)
        elif isinstance(message, EpisodeEvent):
            self.assembler(message.robot_id).on_event(message)
        self._log_new_episodes()  # a frame commits an episode too, when its end event came first

    def tick(self) -> None:
        """Let time-outs fire (episodes whose last frames never came)."""
        for assembler in self.assemblers.values():
            assembler.drain()
        self._log_new_episodes()

    def _writer(self, start: dict[str, Any], frame: Frame, robot_id: str) -> DatasetWriter:
        dataset = check_segment(str(start.get("dataset", "default")), "dataset name")
        key = (dataset, robot_id)
        if key not in self.writers:
            path = self.root / dataset / robot_id
            if (path / "meta" / "info.json").exists():
                self.writers[key] = DatasetWriter.open(path)
            else:
                self.writers[key] = DatasetWriter.create(path, fps=self.fps, features=features_for_frame(frame),
                                                         robot_type="floating_gripper", lossless=self.lossless)
            log.info("recording robot %s into %s", robot_id, path)
            self._logged[key] = self.writers[key].num_episodes  # what was there before goes to Rerun with `view`
        return self.writers[key]

    def _log_new_episodes(self) -> None:
        if self.rerun == "off":
            return
        for key, writer in self.writers.items():
            if writer.num_episodes > self._logged[key]:
                self._log_to_rerun(key, self._logged[key])
                self._logged[key] = writer.num_episodes

    def _log_to_rerun(self, key: tuple[str, str], first: int) -> None:
        """Log the dataset's episodes from ``first`` on to its recording."""
        import rerun as rr

        from services.recorder.visualize import APPLICATION_ID, log_episode
        from shared.dataset import DatasetReader

        if key not in self._recordings:
            rec = rr.RecordingStream(APPLICATION_ID, recording_id=f"{self.root.name}-{key[0]}-{key[1]}")
            if self.rerun == "file":
                rec.save(self.root / key[0] / f"{key[1]}.rrd")
            else:
                rec.connect_grpc(self.rerun_url)
            self._recordings[key] = rec
        if key in self._readers:
            self._readers[key].refresh()
        else:
            self._readers[key] = DatasetReader(self.root / key[0] / key[1])
        reader = self._readers[key]
        for episode in range(first, reader.num_episodes):
            log_episode(self._recordings[key], reader, episode)

    def listing(self) -> dict[str, Any]:
        return {f"{d}/{r}": {"path": str(self.root / d / r), "episodes": w.num_episodes, "frames": w.num_frames}
                for (d, r), w in self.writers.items()}

    def busy(self) -> bool:
        return any(a.waiting for a in self.assemblers.values())

    def close(self) -> None:
        for rec in self._recordings.values():
            rec.flush()
            rec.disconnect()
        for writer in self.writers.values():
            writer.close()


class RecorderService(Service):
    role = "recorder"
    config: RecorderConfig

    def setup(self) -> None:
        cfg, bus = self.config, self.bus
        self.recorder = Recorder(Path(cfg.root) / cfg.run_id, cfg.fps, cfg.end_timeout_s, cfg.lossless,
                                 cfg.rerun, cfg.rerun_url)
        # Frames may be lost under overload (loudly); events never are: they are few, and an episode
        # whose end event is lost could never be committed. The assembler does not depend on
        # the order between the two queues.
        self.inbox: queue.Queue[Message] = queue.Queue(maxsize=cfg.queue_capacity)
        self.event_inbox: queue.Queue[EpisodeEvent] = queue.Queue(maxsize=EVENT_QUEUE_CAPACITY)
        self.received = 0
        self.dropped: dict[str, int] = {}
        self._stop = threading.Event()
        self._lock = threading.Lock()
        bus.on_message(bus.keys.all_frames(), Frame, self._enqueue)
        bus.on_message(bus.keys.all_events(), EpisodeEvent, self._enqueue_event)
        key = lambda op: bus.keys.service_op(self.role, cfg.instance, op)  # noqa: E731
        bus.serve(key("list"), lambda _c: Reply(data=self._locked(self.recorder.listing)), Command, self.role)
        bus.serve(key("stats"), lambda _c: Reply(data=self.stats()), Command, self.role)
        # flush waits for the writer: off Zenoh's thread, or it would block the frames it waits for
        self._flusher = ThreadPoolExecutor(max_workers=1, thread_name_prefix="recorder-flush")
        bus.serve(key("flush"), self._flush, Command, self.role, executor=self._flusher)
        self._thread = threading.Thread(target=self._run, name="recorder-writer", daemon=True)
        self._thread.start()

    def _enqueue(self, message: Message) -> None:
        """On Zenoh's thread: never block, never lose quietly."""
        try:
            self.inbox.put_nowait(message)
            self.received += 1
        except queue.Full:
            robot = message.observation.robot_id if isinstance(message, Frame) else message.robot_id
            self.dropped[robot] = self.dropped.get(robot, 0) + 1
            if self.dropped[robot] in (1, 10, 100) or self.dropped[robot] % 1000 == 0:
                log.error("RECORDER CANNOT KEEP UP: queue of %d full, %d message(s) of robot %s lost so far",
                          self.config.queue_capacity, self.dropped[robot], robot)

    def _enqueue_event(self, event: EpisodeEvent) -> None:
        try:
            self.event_inbox.put_nowait(event)
        except queue.Full:
            log.error("RECORDER CANNOT KEEP UP: %d events queued; event %s of robot %s lost",
                      EVENT_QUEUE_CAPACITY, event.kind, event.robot_id)

    def _next_message(self) -> Message | None:
        try:
            return self.event_inbox.get_nowait()
        except queue.Empty:
            pass
        try:
            return self.inbox.get(timeout=POLL_S)
        except queue.Empty:
            return None

    def _pending(self) -> bool:
        return not (self.inbox.empty() and self.event_inbox.empty())

    def _run(self) -> None:
        reported: dict[str, int] = {}
        while not self._stop.is_set():
            message = self._next_message()
            with self._lock:
                for robot, count in list(self.dropped.items()):
                    if count > reported.get(robot, 0):
                        self.recorder.assembler(robot).frames_lost(count - reported.get(robot, 0))
                        reported[robot] = count
                try:
                    if message is not None:
                        self.recorder.handle(message)
                    self.recorder.tick()
                except Exception:  # one bad episode must not stop recording the others
                    log.exception("recording failed for %r", message)

    def _locked(self, fn):
        with self._lock:
            return fn()

    def _flush(self, command: Command) -> Reply:
        timeout = float(command.args.get("timeout_s", 10.0))
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if not self._pending() and self._locked(lambda: not self.recorder.busy()):
                return Reply(data={"flushed": True, **self._locked(self.recorder.listing)})
            time.sleep(POLL_S)
        return Reply(data={"flushed": False, "queued": self.inbox.qsize()})

    def stats(self) -> dict[str, Any]:
        with self._lock:
            per_robot = {robot: {
                "committed": a.stats.committed, "discarded": a.stats.discarded, "incomplete": a.stats.incomplete,
                "frames_written": a.stats.frames_written, "frames_dropped": a.stats.frames_dropped,
                "last_commit_s": round(a.stats.last_commit_s, 4),
            } for robot, a in self.recorder.assemblers.items()}
        return {"received": self.received, "queued": self.inbox.qsize(), "dropped": dict(self.dropped),
                "robots": per_robot}

    def describe(self) -> dict[str, Any]:
        return {"root": str(self.recorder.root), "datasets": self._locked(self.recorder.listing)}

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self._flusher.shutdown(wait=False, cancel_futures=True)
        with self._lock:
            self.recorder.close()
