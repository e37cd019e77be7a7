"""One job dealt between robots and merged back: seed order, rates, estimates, failures."""

import os
import signal
import threading
import time

import pytest

from services.improve.robots import RobotReply, deal, merge_collected, merge_evaluations, on_robots
from services.shooter.evaluate import EpisodeOutcome, summarize
from shared.messages import Command, Reply


def test_deal_alternates_seeds_and_leaves_out_idle_robots():
    assert deal([10, 11, 12, 13, 14], ["r0", "r1"]) == {"r0": [10, 12, 14], "r1": [11, 13]}
    assert deal([10], ["r0", "r1", "r2"]) == {"r0": [10]}
    with pytest.raises(ValueError, match="no robots"):
        deal([1], [])


def _rollout(seed, steps=10):
    return {"seed": seed, "status": "complete", "steps": steps}


def test_on_robots_runs_the_shares_side_by_side_and_merges_in_seed_order():
    both_running = threading.Barrier(2, timeout=5)  # neither share returns before the other started

    def client(robot):
        def call(command):
            both_running.wait()
            return Reply(data={"rollouts": [_rollout(s, 20 if robot == "r1" else 10)
                                            for s in reversed(command.args["seeds"])]})
        return call

    command = Command(name="collect", args={"seeds": [5, 6, 7, 8, 9], "round": 1, "params": {"n_exec": 8}})
    replies = on_robots(command, {"r0": client("r0"), "r1": client("r1")}, ["r0", "r1"])
    merged = merge_collected(command.args["seeds"], replies)
    assert [r["seed"] for r in merged["rollouts"]] == [5, 6, 7, 8, 9]
    assert [r["robot"] for r in merged["rollouts"]] == ["r0", "r1", "r0", "r1", "r0"]
    per_robot = [sum(r["steps"] for r in replies[robot].data["rollouts"]) / replies[robot].wall_s
                 for robot in ("r0", "r1")]
    assert merged["control_hz"] == pytest.approx(sum(per_robot) / 2, rel=1e-3)


def test_a_failing_robot_fails_the_job_after_the_others_finish():
    finished = []

    def healthy(command):
        time.sleep(0.3)  # still running when the other robot has failed
        finished.append(command.args["seeds"])
        return Reply(data={"rollouts": [_rollout(s) for s in command.args["seeds"]]})

    def broken(command):
        raise TimeoutError("shooter r1 did not answer")

    with pytest.raises(TimeoutError, match="r1"):
        on_robots(Command(name="collect", args={"seeds": [1, 2, 3]}), {"r0": healthy, "r1": broken}, ["r0", "r1"])
    assert finished == [[1, 3]]


def test_an_interrupt_is_raised_at_once_while_robots_still_run():
    release = threading.Event()

    def stuck(command):  # a shooter mid-collection: it answers when it is done
        release.wait(10)
        return Reply(data={"rollouts": []})

    # a shell's background job starts with SIGINT ignored (CI): Ctrl-C as a terminal delivers it
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    threading.Timer(0.2, os.kill, (os.getpid(), signal.SIGINT)).start()  # Ctrl-C
    started = time.monotonic()
    try:
        with pytest.raises(KeyboardInterrupt):
            on_robots(Command(name="collect", args={"seeds": [1, 2]}), {"r0": stuck, "r1": stuck}, ["r0", "r1"])
        assert time.monotonic() - started < 2.0
    finally:
        release.set()
        signal.signal(signal.SIGINT, previous)


def test_one_robot_runs_on_the_callers_thread():
    threads = []

    def client(command):
        threads.append(threading.current_thread())
        return Reply(data={"rollouts": [_rollout(s) for s in command.args["seeds"]]})

    on_robots(Command(name="collect", args={"seeds": [1, 2]}), {"r0": client}, ["r0"])
    assert threads == [threading.current_thread()]


def test_merged_rollouts_must_cover_the_seeds():
    replies = {"r0": RobotReply({"rollouts": [_rollout(1)]}, 1.0), "r1": RobotReply({"rollouts": [_rollout(1)]}, 1.0)}
    with pytest.raises(ValueError, match=r"missing \[2\]"):
        merge_collected([1, 2], replies)


def _episodes(seeds, success):
    return [{"seed": s, "success": success(s), "progress": 0.5, "steps": 40, "failures": []} for s in seeds]


def test_merged_evaluation_is_the_evaluation_of_all_episodes_in_seed_order():
    seeds = list(range(900, 910))
    success = lambda s: s % 3 == 0  # noqa: E731
    shares = deal(seeds, ["r0", "r1"])
    replies = {r: RobotReply({"episodes": _episodes(share, success), "checkpoint": "ck-1"}, 1.0)
               for r, share in shares.items()}
    merged = merge_evaluations(seeds, replies)
    alone = summarize([EpisodeOutcome.from_dict(e) for e in _episodes(seeds, success)]).as_dict()
    episodes = merged.pop("episodes")
    assert [e.pop("robot") for e in episodes] == ["r0", "r1"] * 5 and episodes == _episodes(seeds, success)
    assert merged == {**{k: v for k, v in alone.items() if k != "episodes"}, "checkpoint": "ck-1"}


def test_robots_that_evaluated_different_checkpoints_are_refused():
    replies = {"r0": RobotReply({"episodes": _episodes([1], bool), "checkpoint": "ck-1"}, 1.0),
               "r1": RobotReply({"episodes": _episodes([2], bool), "checkpoint": "ck-2"}, 1.0)}
    with pytest.raises(ValueError, match="different checkpoints"):
        merge_evaluations([1, 2], replies)


def test_a_robot_service_a_first_liveliness_query_missed_is_asked_for_again():
    from services.improve.robots import missing_robot_services

    answers = iter([[("sim", "r0")], [("sim", "r0"), ("shooter", "r0")]])  # the first query misses the shooter
    assert missing_robot_services(lambda _timeout: next(answers), ["r0"], timeout=5.0) == []
    started = time.monotonic()
    assert missing_robot_services(lambda _timeout: [("sim", "r0")], ["r0", "r1"], timeout=0.5) == \
        ["shooter/r0", "sim/r1", "shooter/r1"]
    assert time.monotonic() - started < 3.0  # bounded: a missing service is reported, never waited for forever


def test_a_run_names_the_robot_services_its_stack_lacks(processes, run_id, port, bus, tmp_path):
    from services.improve.config import ImproveConfig
    from services.improve.pipeline import Experiment, StackIncomplete

    processes.service("services.sim", run_id, port, "--task", "drawer", "--instance", "r0", "--cameras", "")
    deadline = time.monotonic() + 30  # the test's bus connects (retrying) once the sim listens
    while ("sim", "r0") not in bus.alive(0.5) and time.monotonic() < deadline:
        time.sleep(0.2)
    experiment = Experiment(ImproveConfig(task="drawer", out=str(tmp_path), robots=2), bus, say=lambda _: None)
    with pytest.raises(StackIncomplete, match=r"no live shooter/r0, sim/r1, shooter/r1: a run with robots 2"):
        experiment.check_robots()
    assert not (tmp_path / "state.json").exists()  # refused before anything is recorded


def test_a_running_stack_has_as_many_robots_as_it_has_sim_and_shooter_pairs_from_r0():
    from shared.services import live_robots

    pair = lambda r: [("sim", r), ("shooter", r)]  # noqa: E731
    assert live_robots([("policy", "0"), *pair("r0"), *pair("r1")]) == 2
    assert live_robots([*pair("r0"), ("sim", "r1"), *pair("r2")]) == 1  # r1 has no shooter: the count ends there
    assert live_robots([*pair("r1")]) == 0


def test_a_run_on_a_running_stack_collects_on_every_robot_it_has_unless_told():
    from services.improve.cli import on_connected_stack
    from services.improve.config import ImproveConfig

    two = [("router", "0"), ("sim", "r0"), ("shooter", "r0"), ("sim", "r1"), ("shooter", "r1")]
    assert on_connected_stack(ImproveConfig(task="stack3"), two).robot_ids == ("r0", "r1")
    assert on_connected_stack(ImproveConfig(task="drawer"), two).robot_ids == ("r0", "r1")
    assert on_connected_stack(ImproveConfig(task="stack3"), []).robot_ids == ("r0",)  # then refused by name
    assert on_connected_stack(ImproveConfig(task="stack3", robots=1), two).robot_ids == ("r0",)


def test_a_run_refuses_a_stack_whose_chunk_servers_sample_at_another_noise_scale(processes, run_id, port, bus,
                                                                                  tmp_path):
    from services.improve.config import ImproveConfig
    from services.improve.pipeline import Experiment, StackMismatch
    from shared.ports import free_port

    processes.service("services.policy", run_id, port, "--task", "stack3", "--noise-scale", "0.5")
    processes.service("services.skills", run_id, free_port(), "--connect", f"tcp/127.0.0.1:{port}")
    deadline = time.monotonic() + 30
    while not {("policy", "0"), ("skills", "0")} <= set(bus.alive(0.5)) and time.monotonic() < deadline:
        time.sleep(0.2)
    experiment = Experiment(ImproveConfig(task="stack3", out=str(tmp_path)), bus, say=lambda _: None)
    with pytest.raises(StackMismatch, match=r"policy server samples at noise_scale 0.5, this run at 0.3: restart it "
                                            r"with --noise-scale 0.3, or run with --policy-noise-scale 0.5"):
        experiment.check_sampling()
    Experiment(ImproveConfig(task="stack3", out=str(tmp_path), policy_noise_scale=0.5, skill_noise_scale=1.0), bus,
               say=lambda _: None).check_sampling()  # the stack's own settings: accepted
