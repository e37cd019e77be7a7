"""`<out>/state.json`: a resume must use the settings the run was started with."""

import json

import pytest

from services.improve.config import ImproveConfig
from services.improve.pipeline import SettingsMismatch, State


def settings(tmp_path, task="drawer", **changes):
    return ImproveConfig(task=task, out=str(tmp_path), **changes).recorded()


def test_the_first_run_records_its_settings(tmp_path):
    State(tmp_path / "state.json").adopt(settings(tmp_path))
    assert json.loads((tmp_path / "state.json").read_text())["config"]["task"] == "drawer"


def test_a_resume_may_add_rounds_but_not_change_what_finished_phases_used(tmp_path):
    State(tmp_path / "state.json").adopt(settings(tmp_path))
    State(tmp_path / "state.json").adopt(settings(tmp_path, rounds=6, threads=1))  # more rounds: fine
    State(tmp_path / "state.json").adopt(settings(tmp_path, robots=2))  # the rest of the run on two robots: fine
    with pytest.raises(SettingsMismatch, match=r"finetune_steps 1500 -> 3000.*seed 0 -> 1.*new --out"):
        State(tmp_path / "state.json").adopt(settings(tmp_path, seed=1, finetune_steps=3000))
    assert json.loads((tmp_path / "state.json").read_text())["config"]["seed"] == 0  # the record is kept


def test_a_run_directory_from_before_settings_were_recorded_adopts_the_current_ones(tmp_path):
    (tmp_path / "state.json").write_text(json.dumps({"phases": {"demos": {"path": "d0"}}, "rounds": []}))
    state = State(tmp_path / "state.json")
    state.adopt(settings(tmp_path))
    assert state.done("demos") == {"path": "d0"} and state.data["config"]["task"] == "drawer"


def test_a_run_recorded_before_a_setting_existed_resumes_with_the_value_it_ran_with(tmp_path):
    old = settings(tmp_path, per_skill=False, skill_hold_steps=0)
    for added in ("per_skill", "skill_hold_steps"):
        del old[added]
    (tmp_path / "state.json").write_text(json.dumps({"phases": {}, "rounds": [], "config": old}))
    State(tmp_path / "state.json").adopt(settings(tmp_path, per_skill=False, skill_hold_steps=0))
    with pytest.raises(SettingsMismatch, match=r"per_skill False -> True.*skill_hold_steps 0 -> 24"):
        State(tmp_path / "state.json").adopt(settings(tmp_path))


def test_a_task_default_is_recorded_as_what_it_resolved_to(tmp_path):
    assert settings(tmp_path)["policy_steps"] == 3000 and settings(tmp_path, "stack3")["policy_steps"] == 8_000
    old = {**settings(tmp_path, "stack3"), "policy_steps": 3000}  # a Stack-3 run from before its default rose
    (tmp_path / "state.json").write_text(json.dumps({"phases": {}, "rounds": [], "config": old}))
    with pytest.raises(SettingsMismatch, match=r"policy_steps 3000 -> 8000"):
        State(tmp_path / "state.json").adopt(settings(tmp_path, "stack3"))
    State(tmp_path / "state.json").adopt(settings(tmp_path, "stack3", policy_steps=3000))


def test_a_drawer_run_from_before_its_loop_defaults_resumes_only_with_the_old_ones(tmp_path):
    old = {**settings(tmp_path), "rollouts": 20}
    del old["verify_every"]  # recorded before the setting existed: it ran by the paper's rule
    (tmp_path / "state.json").write_text(json.dumps({"phases": {}, "rounds": [], "config": old}))
    with pytest.raises(SettingsMismatch, match=r"rollouts 20 -> 240.*verify_every 0 -> 4"):
        State(tmp_path / "state.json").adopt(settings(tmp_path))
    State(tmp_path / "state.json").adopt(settings(tmp_path, rollouts=20, verify_every=0))


def test_a_config_rebuilt_from_a_record_runs_the_loop_the_run_ran(tmp_path):
    old = {**settings(tmp_path), "rollouts": 20}
    del old["verify_every"]
    rebuilt = ImproveConfig.from_recorded(old, out="elsewhere")
    assert (rebuilt.n_rollouts, rebuilt.shooting().verify_every, rebuilt.out) == (20, 0, "elsewhere")
    assert ImproveConfig.from_recorded(settings(tmp_path)).shooting().verify_every == 4


def test_a_run_from_before_policy_exec_existed_executed_8_actions_per_chunk(tmp_path):
    old = settings(tmp_path)
    del old["policy_exec"]
    assert ImproveConfig.from_recorded(old).shooting().n_exec == 8
    (tmp_path / "state.json").write_text(json.dumps({"phases": {}, "rounds": [], "config": old}))
    State(tmp_path / "state.json").adopt(settings(tmp_path))
    with pytest.raises(SettingsMismatch, match=r"policy_exec 8 -> 4"):
        State(tmp_path / "state.json").adopt(settings(tmp_path, policy_exec=4))


def test_an_update_mixes_d0_with_every_rounds_recorded_repairs_at_the_repair_weight(tmp_path):
    from services.improve.pipeline import update_mix

    rounds = []
    for k, robots in enumerate((("r0", "r1"), ("r0",))):
        rounds.append([tmp_path / f"round-{k}" / robot for robot in robots])
        for path in rounds[-1]:
            if (k, path.name) != (0, "r1"):  # r1 recorded nothing in round 0: no dataset there
                (path / "meta").mkdir(parents=True)
                (path / "meta" / "info.json").write_text("{}")
    parts = update_mix(ImproveConfig(task="stack3", repair_weight=5.0), tmp_path / "d0", rounds)
    assert [(p.path, p.take, p.weight) for p in parts] == [
        (str(tmp_path / "d0"), "all", 1.0),
        (str(tmp_path / "round-0" / "r0"), "repairs", 5.0),
        (str(tmp_path / "round-1" / "r0"), "repairs", 5.0)]
