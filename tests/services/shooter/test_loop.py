"""The shooting state machine against scripted policy, critic, judge and skills on a real sim."""

import threading
import time

import numpy as np
import pytest

from services.shooter.loop import ShootingLoop, ShootingParams
from services.sim.robot import SimRobot
from shared.errors import RequestTimeout, ServiceUnavailable
from shared.messages import JudgeVerdict
from sim.env import Env

STAGES = ["pick_red", "place_red_on_green", "pick_blue", "place_blue_on_red"]


class Hold:
    """A chunk source that keeps the gripper where it is (a policy or a skill)."""

    def __init__(self, robot):
        self.robot = robot
        self.calls = 0

    def sample(self, obs, noise=None):
        self.calls += 1
        return np.tile(self.robot.hold_action(), (16, 1))


class Skills:
    def __init__(self, robot):
        self.hold = Hold(robot)
        self.asked = []

    def descriptions(self):
        return {"pick_red": "pick up the red cube", "place_red_on_green": "place the red cube on the green cube"}

    def sample(self, skill, obs):
        self.asked.append(skill)
        return self.hold.sample(obs)


class ScriptedCritic:
    """Values from a list (then ``rest``); raises the exception if one is scripted."""

    def __init__(self, values, rest=0.5):
        self.values, self.rest = list(values), rest

    def value(self, obs, chunk):
        v = self.values.pop(0) if self.values else self.rest
        if isinstance(v, Exception):
            raise v
        return v


class ScriptedJudge:
    def __init__(self, verify=(True,), complete=True, select=(0, "pick_red")):
        self.verify, self.complete, self.select = list(verify), complete, select
        self.requests = []

    def ask(self, request):
        self.requests.append(request)
        if request.question == "select":
            stage, skill = self.select
            return JudgeVerdict(question="select", answer=skill is not None, stage=stage, skill=skill)
        if request.question == "verify":
            return JudgeVerdict(question="verify", answer=self.verify.pop(0) if self.verify else True,
                                stage=request.stage, skill=request.skill)
        return JudgeVerdict(question="complete", answer=self.complete)


@pytest.fixture
def robot():
    return SimRobot("r0", Env("stack3", cameras=(), time_limit_s=8.0))  # 80 steps


def make_loop(robot, critic, judge, **params):
    events = []
    loop = ShootingLoop(robot, Hold(robot), critic, Skills(robot), judge, ShootingParams(**params),
                        lambda kind, ep, step, data: events.append((kind, step, data)),
                        instruction="stack", stages=STAGES)
    return loop, events


def kinds(events):
    return [k for k, _, _ in events]


def test_no_trigger_policy_runs_to_the_time_limit(robot):
    loop, events = make_loop(robot, ScriptedCritic([]), ScriptedJudge())
    result = loop.run(seed=0)
    assert result.status == "complete" and result.steps == 80 and result.triggers == 0
    assert kinds(events) == ["episode_start", "complete", "episode_end"]
    assert events[-1][2]["frames"] == 80


def test_trigger_select_accept_handback(robot):
    loop, events = make_loop(robot, ScriptedCritic([-0.4]), ScriptedJudge(verify=[True]), consecutive_ok=2)
    result = loop.run(seed=0)
    assert kinds(events)[:6] == ["episode_start", "trigger", "select", "skill_start", "verify", "handback"]
    (segment,) = result.segments
    assert (segment.skill, segment.stage, segment.start, segment.end, segment.accepted) == ("pick_red", 0, 0, 8, True)
    assert result.status == "complete" and result.steps == 80


class RobotWatchingCritic:
    """A critic that records whether the robot began executing a chunk while it scored one."""

    def __init__(self, robot, values):
        self.robot, self.values, self.overlapped = robot, list(values), []

    def value(self, obs, chunk):
        if not self.values:
            return 0.5  # the policy's checks after the handback: nothing to watch
        self.robot.scoring.set()
        self.overlapped.append(self.robot.stepping.wait(timeout=2.0))
        return self.values.pop(0)


class RendezvousRobot(SimRobot):
    """A sim robot whose chunk waits (briefly) for a critic to be scoring before it executes."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.stepping, self.scoring = threading.Event(), threading.Event()

    def step(self, actions, *args, **kwargs):
        self.stepping.set()
        try:
            self.scoring.wait(timeout=0.5)
            self.scoring.clear()
            time.sleep(0.05)  # the critic, already scoring, sees the chunk under way
            return super().step(actions, *args, **kwargs)
        finally:
            self.stepping.clear()


def test_the_critic_scores_a_skill_chunk_while_the_robot_executes_it():
    robot = RendezvousRobot("r0", Env("stack3", cameras=(), time_limit_s=8.0))
    critic = RobotWatchingCritic(robot, [-0.4, -0.1, 0.3, 0.2])
    loop, events = make_loop(robot, critic, ScriptedJudge(verify=[True]), consecutive_ok=2, skill_exec=4)
    result = loop.run(seed=0)
    # the trigger check of the policy's chunk runs before anything moves; the skill's checks overlap
    assert critic.overlapped[0] is False and all(critic.overlapped[1:4])
    (verify,) = [data for kind, _, data in events if kind == "verify"]
    assert verify["checks"] == [[0, 4, -0.1], [4, 4, 0.3], [8, 4, 0.2]]
    assert result.segments[0].end == 12 and result.timings["critic"] > 0 and result.timings["robot"] > 0


def test_rejected_trial_retries_the_same_skill(robot):
    judge = ScriptedJudge(verify=[False, True])
    loop, events = make_loop(robot, ScriptedCritic([-0.4]), judge, consecutive_ok=1)
    result = loop.run(seed=0)
    assert [s.accepted for s in result.segments] == [False, True]
    assert {s.skill for s in result.segments} == {"pick_red"}
    assert result.retries == 1
    assert "retry" in kinds(events)
    verifies = [r for r in judge.requests if r.question == "verify"]
    assert all(r.stage == 0 and r.skill == "pick_red" for r in verifies)


def test_verify_every_hands_back_when_the_judge_sees_the_stage_done(robot):
    # the critic never allows c = 8 in a row; the judge says "not yet" at 8 skill actions, "done" at 16
    judge = ScriptedJudge(verify=[False, True])
    loop, events = make_loop(robot, ScriptedCritic([-0.4] + [-0.1] * 4), judge, verify_every=8, skill_exec=4)
    result = loop.run(seed=0)
    (segment,) = result.segments
    assert (segment.start, segment.end, segment.accepted) == (0, 16, True)
    assert result.retries == 0 and "retry" not in kinds(events)
    (verify,) = [data for kind, _, data in events if kind == "verify"]
    assert verify["accepted"] and verify["not_yet"] == [8] and len(verify["checks"]) == 4
    assert [r.question for r in judge.requests].count("verify") == 2


def test_verify_every_still_verifies_at_the_budget(robot):
    # "not yet" at every probe: the trial runs to M and the final verification's rejection is a retry
    judge = ScriptedJudge(verify=[False] * 4 + [False, True])
    loop, events = make_loop(robot, ScriptedCritic([-0.4] + [-0.1] * 12), judge, verify_every=8, max_skill_actions=40)
    result = loop.run(seed=0)
    first, second = result.segments[:2]
    assert (first.end - first.start, first.accepted) == (40, False)
    assert result.retries == 1 and second.accepted and second.end - second.start == 8
    first_verify = next(data for kind, _, data in events if kind == "verify")
    assert first_verify["not_yet"] == [8, 16, 24, 32]


def test_retry_budget_exhausted_discards_the_rollout(robot):
    loop, events = make_loop(robot, ScriptedCritic([-0.4]), ScriptedJudge(verify=[False] * 10), consecutive_ok=1,
                             max_retries=3)
    result = loop.run(seed=0)
    assert result.status == "discarded" and len(result.segments) == 4
    assert kinds(events)[-1] == "discard" and "episode_end" not in kinds(events)


def test_skill_stops_at_its_action_budget(processes=None):
    robot = SimRobot("r0", Env("stack3", cameras=(), time_limit_s=20.0))
    loop, _ = make_loop(robot, ScriptedCritic([-0.4], rest=-0.1), ScriptedJudge(verify=[True]),
                        max_skill_actions=100)
    result = loop.run(seed=1)
    segment = result.segments[0]
    assert segment.end - segment.start == 100


def test_incomplete_rollout_is_reported(robot):
    loop, events = make_loop(robot, ScriptedCritic([]), ScriptedJudge(complete=False))
    result = loop.run(seed=0)
    assert result.status == "incomplete" and not result.judge_complete
    assert events[-1][2]["judge_verdict"] == {"complete": False}


def test_judge_says_no_repair_needed_policy_continues(robot):
    loop, events = make_loop(robot, ScriptedCritic([-0.4]), ScriptedJudge(select=(None, None)))
    result = loop.run(seed=0)
    assert result.triggers == 1 and result.segments == [] and result.steps == 80


def test_early_completion_check_ends_the_rollout(robot):
    loop, _ = make_loop(robot, ScriptedCritic([]), ScriptedJudge(complete=True), complete_check_every=2)
    assert loop.run(seed=0).steps == 16


def test_service_timeout_ends_rollout_as_infrastructure_failure_and_next_runs(robot):
    critic = ScriptedCritic([0.5, RequestTimeout("skillshot/x/srv/value/stack3/score", "value", 1.0)])
    loop, events = make_loop(robot, critic, ScriptedJudge())
    result = loop.run(seed=0)
    assert result.status == "failed-infrastructure" and "value service" in result.error
    assert kinds(events)[-2:] == ["infrastructure_failure", "discard"]
    assert loop.run(seed=1).status == "complete"


def test_sim_down_at_reset_is_an_infrastructure_failure_without_events(robot):
    class DeadRobot:
        def reset(self, seed=None):
            raise ServiceUnavailable("skillshot/x/robot/r0/sim/reset", "sim")

    loop, events = make_loop(robot, ScriptedCritic([0.5]), ScriptedJudge())
    loop.robot = DeadRobot()
    result = loop.run(seed=3)
    assert result.status == "failed-infrastructure" and "sim service" in result.error and result.steps == 0
    assert events == []  # no episode began, so none is announced (or left open in the recorder)


def test_evaluation_mode_uses_no_critic_or_skills(robot):
    events = []
    loop = ShootingLoop(robot, Hold(robot), None, None, ScriptedJudge(), ShootingParams(shoot=False),
                        lambda *e: events.append(e), instruction="stack", stages=STAGES)
    assert loop.run(seed=0, kind="eval").status == "complete"


def test_audit_records_ground_truth_beside_each_judge_decision(robot):
    loop, events = make_loop(robot, ScriptedCritic([-0.4]), ScriptedJudge(verify=[True]), consecutive_ok=1,
                             audit=True)
    loop.run(seed=0)
    audited = {kind: data["truth"] for kind, _, data in events if "truth" in data}
    assert set(audited) == {"select", "verify", "complete"}
    assert audited["select"]["stage_index"] == 0 and audited["complete"]["success"] is False
