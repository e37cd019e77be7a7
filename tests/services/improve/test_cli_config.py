"""`skillshot improve` settings: every ImproveConfig field is a flag; booleans parse as words."""

import pytest

from services.improve.cli import _parse


def test_boolean_flags_parse_true_and_false():
    assert _parse(["--task", "drawer", "--policy-relative", "true"])[0].policy_relative is True
    assert _parse(["--task", "drawer", "--policy-relative", "false"])[0].policy_relative is False
    assert _parse(["--task", "drawer"])[0].policy_relative is True  # the default


def test_a_non_boolean_is_refused(capsys):
    with pytest.raises(SystemExit):
        _parse(["--policy-relative", "maybe"])
    assert "not a boolean" in capsys.readouterr().err


def test_quick_preset_and_an_override_combine():
    cfg, _ = _parse(["--quick", "--task", "drawer", "--rounds", "3"])
    assert cfg.rounds == 3 and cfg.rollouts == 6 and str(cfg.out).endswith("drawer-quick")


def test_help_explains_every_setting(capsys, monkeypatch):
    import dataclasses

    monkeypatch.setenv("COLUMNS", "2000")  # argparse wraps (and hyphen-breaks) help to the terminal width
    from services.improve.config import ImproveConfig

    with pytest.raises(SystemExit):
        _parse(["--help"])
    shown = capsys.readouterr().out
    for f in dataclasses.fields(ImproveConfig):
        assert f.metadata.get("help"), f"ImproveConfig.{f.name} has no help text"
        assert f.metadata["help"] in shown, f"--{f.name} is listed without its help"


def test_the_task_policy_model_follows_the_representation_setting():
    from services.improve.config import ImproveConfig

    relative = ImproveConfig(task="stack3").policy_model()
    assert relative == {"obs_mode": "state", "hidden_dim": 256, "num_layers": 3, "relative_actions": True,
                        "yaw_features": True}
    absolute = ImproveConfig(task="stack3", policy_relative=False, obs_mode="rgb", policy_hidden_dim=128, policy_layers=2)
    assert absolute.policy_model() == {"obs_mode": "rgb", "hidden_dim": 128, "num_layers": 2}


def test_the_task_policys_size_is_the_tasks_unless_told():
    from services.improve.config import ImproveConfig

    drawer = ImproveConfig(task="drawer")
    assert (drawer.policy_model()["hidden_dim"], drawer.policy_model()["num_layers"]) == (512, 4)
    assert (drawer.recorded()["policy_hidden_dim"], drawer.recorded()["policy_layers"]) == (512, 4)  # as resolved
    assert _parse(["--task", "drawer", "--policy-hidden-dim", "256"])[0].policy_model()["hidden_dim"] == 256
    before = ImproveConfig.from_recorded({"task": "drawer"})  # a run recorded before the setting existed
    assert (before.n_policy_hidden_dim, before.n_policy_layers) == (256, 3)
    with pytest.raises(ValueError, match="policy_hidden_dim and policy_layers must be >= 0"):
        ImproveConfig(task="drawer", policy_layers=-1)


@pytest.mark.parametrize("noise", [-0.01, 0.5, float("nan")])
def test_an_impossible_skill_demo_disturbance_is_refused(noise):
    from services.improve.config import ImproveConfig

    with pytest.raises(ValueError, match="skill_action_noise"):
        ImproveConfig(task="drawer", skill_action_noise=noise)
    assert _parse(["--task", "drawer", "--skill-action-noise", "0.015"])[0].skill_action_noise == 0.015


def test_skill_layout_and_hold_steps_are_settings():
    from services.improve.config import ImproveConfig

    config = _parse(["--task", "drawer", "--per-skill", "false", "--skill-hold-steps", "0"])[0]
    assert config.per_skill is False and config.skill_hold_steps == 0
    assert ImproveConfig(task="drawer").per_skill, "one model per skill is the default"
    with pytest.raises(ValueError, match="skill_hold_steps"):
        ImproveConfig(task="drawer", skill_hold_steps=-1)


def test_the_skills_masked_proprio_is_a_list_of_known_names():
    from services.improve.config import ImproveConfig

    assert ImproveConfig(task="drawer").skill_masked_proprio == ("width",)
    assert _parse(["--task", "drawer", "--skill-masked-proprio", ""])[0].skill_masked_proprio == ()
    assert _parse(["--skill-masked-proprio", "width,ee_z"])[0].recorded()["skill_masked_proprio"] == ["width", "ee_z"]
    with pytest.raises(ValueError, match="unknown proprio features \\['grip'\\]"):
        ImproveConfig(task="drawer", skill_masked_proprio=("grip",))


def test_skills_read_their_stages_objects_only_when_asked():
    from services.improve.config import ImproveConfig

    library = {"pick_red": "pick up the red cube", "place_red_on_green": "place the red cube on the green cube"}
    assert ImproveConfig(task="stack3").skill_inputs(library) == {}
    assert _parse(["--skill-object-inputs", "true"])[0].skill_inputs(library) == {
        "pick_red": ("red",), "place_red_on_green": ("red", "green")}
    assert ImproveConfig(task="drawer", skill_object_inputs=True).skill_inputs({"open_drawer": "open it"}) == {}
    with pytest.raises(ValueError, match="skill_object_inputs needs per_skill"):
        ImproveConfig(task="stack3", skill_object_inputs=True, per_skill=False)
    assert ImproveConfig.from_recorded({"task": "stack3"}).skill_object_inputs is False


def test_the_repairs_weight_in_an_update_is_a_positive_setting():
    from services.improve.config import ImproveConfig

    assert ImproveConfig(task="stack3").repair_weight == 1.0
    assert _parse(["--repair-weight", "5"])[0].recorded()["repair_weight"] == 5.0
    with pytest.raises(ValueError, match="repair_weight must be positive, got 0"):
        ImproveConfig(task="stack3", repair_weight=0.0)
    assert ImproveConfig.from_recorded({"task": "stack3"}).repair_weight == 1.0


def test_the_task_policy_reads_every_proprio_feature_unless_told():
    from services.improve.config import ImproveConfig

    assert "masked_proprio" not in ImproveConfig(task="drawer").policy_model()
    masked = _parse(["--task", "drawer", "--policy-masked-proprio", "width"])[0]
    assert masked.policy_model()["masked_proprio"] == ["width"]
    assert masked.recorded()["policy_masked_proprio"] == ["width"]
    with pytest.raises(ValueError, match="policy_masked_proprio: unknown proprio features \\['grip'\\]"):
        ImproveConfig(task="drawer", policy_masked_proprio=("grip",))


def test_expert_demos_use_the_run_cores_only_when_there_are_episodes_enough():
    from services.improve.initial import EPISODES_PER_WORKER, _workers

    assert _workers(400, 2) == 2
    assert _workers(2 * EPISODES_PER_WORKER - 1, 2) == 1  # a second process would not pay for its start
    assert _workers(6, 2) == 1 and _workers(400, 1) == 1


@pytest.mark.parametrize("argv", [["--task", "drawer"], ["--task", "coffee", "--verify-every", "8"]])
def test_the_shooter_started_by_improve_runs_the_loop_the_run_records(argv):
    # the stack's shooter gets its loop parameters as flags; the in-process benches use cfg.shooting()
    from services.improve.cli import _stack_args
    from services.shooter.config import ShooterConfig
    from shared.service import parse_config

    cfg, _ = _parse(argv)
    shooter = parse_config(ShooterConfig, _stack_args(cfg)["shooter"], "shooter", env={})
    assert shooter.params() == cfg.shooting()
    assert cfg.shooting().verify_every == cfg.n_verify_every and cfg.shooting().consecutive_ok == cfg.consecutive_ok


@pytest.mark.parametrize(("argv", "rollouts", "verify_every", "policy_exec"), [
    (["--task", "drawer"], 240, 4, 8),  # Drawer's measured loop
    (["--task", "stack3"], 320, 4, 8),  # Drawer's loop, on two robots, four times the rollouts
    (["--task", "drawer", "--verify-every", "0", "--rollouts", "21", "--policy-exec", "4"], 21, 0, 4),  # flags win
    (["--task", "coffee", "--verify-every", "4", "--policy-exec", "2"], 20, 4, 2),
])
def test_loop_settings_default_per_task_and_are_recorded_as_resolved(argv, rollouts, verify_every, policy_exec):
    cfg, _ = _parse(argv)
    shooting = cfg.shooting()
    assert (cfg.n_rollouts, shooting.verify_every, shooting.n_exec) == (rollouts, verify_every, policy_exec)
    recorded = cfg.recorded()
    assert (recorded["rollouts"], recorded["verify_every"], recorded["policy_exec"]) == (rollouts, verify_every,
                                                                                         policy_exec)


@pytest.mark.parametrize("policy_exec", [-1, 17])
def test_a_policy_exec_outside_one_chunk_is_refused(policy_exec):
    from services.improve.config import CHUNK_HORIZON, ImproveConfig
    from services.learning import ModelConfig

    assert CHUNK_HORIZON == ModelConfig.horizon  # the bound is the chunk the run's models predict
    with pytest.raises(ValueError, match="policy_exec"):
        ImproveConfig(task="stack3", policy_exec=policy_exec)


def test_robots_default_per_task_are_named_r0_r1_and_are_recorded_as_resolved():
    from services.improve.config import ImproveConfig

    with pytest.raises(ValueError, match="robots must be >= 0"):
        ImproveConfig(task="drawer", robots=-1)
    assert ImproveConfig(task="drawer", robots=2).robot_ids == ("r0", "r1")
    assert ImproveConfig(task="stack3").robot_ids == ("r0", "r1") and ImproveConfig(task="drawer").robot_ids == ("r0",)
    assert ImproveConfig(task="stack3").recorded()["robots"] == 2


def test_a_verify_rule_below_the_task_default_sentinel_is_refused():
    from services.improve.config import ImproveConfig

    with pytest.raises(ValueError, match="verify_every"):
        ImproveConfig(task="drawer", verify_every=-2)


@pytest.mark.parametrize("task", ["stack3", "drawer"])
def test_the_runs_requests_carry_its_loop_parameters(task):
    """A stack ``improve`` did not start (``--connect``) collects and evaluates by the run's settings."""
    from services.improve.pipeline import collect_command, evaluate_command
    from services.shooter.loop import ShootingParams

    cfg, _ = _parse(["--task", task, "--policy-exec", "4"])
    collect = collect_command(cfg, 2)
    assert ShootingParams.from_wire(collect.args["params"], shoot=True) == cfg.shooting()
    assert collect.args["seeds"] == cfg.seeds("collect", cfg.n_rollouts, 2) and collect.args["round"] == 2
    evaluation = evaluate_command(cfg)
    assert evaluation.args == {"seeds": cfg.seeds("eval", cfg.n_eval), "n_exec": 4}


def test_the_chunk_servers_noise_scales_default_per_task_reach_the_stack_and_are_recorded():
    from services.improve.cli import _stack_args
    from services.improve.config import ImproveConfig
    from services.policy.service import PolicyConfig
    from services.skills.service import SkillsConfig
    from shared.service import parse_config

    stack3, drawer = _parse(["--task", "stack3"])[0], _parse(["--task", "drawer", "--skill-noise-scale", "0.5"])[0]
    coffee = _parse(["--task", "coffee"])[0]  # a task without a measured scale samples as the model was trained
    assert (stack3.n_policy_noise_scale, stack3.n_skill_noise_scale) == (0.3, 0.3)
    assert (drawer.n_policy_noise_scale, drawer.n_skill_noise_scale) == (0.3, 0.5)
    assert (coffee.n_policy_noise_scale, coffee.n_skill_noise_scale) == (1.0, 1.0)
    for cfg in (stack3, drawer, coffee):
        args = _stack_args(cfg)
        assert parse_config(PolicyConfig, args["policy"], "policy", env={}).noise_scale == cfg.n_policy_noise_scale
        assert parse_config(SkillsConfig, args["skills"], "skills", env={}).noise_scale == cfg.n_skill_noise_scale
    assert stack3.recorded()["policy_noise_scale"] == 0.3 and drawer.recorded()["skill_noise_scale"] == 0.5
    assert ImproveConfig.from_recorded({"task": "stack3"}).n_policy_noise_scale == 1.0  # a run from before: as it ran
    with pytest.raises(ValueError, match="policy_noise_scale must be in \\[0, 1\\]"):
        ImproveConfig(task="stack3", policy_noise_scale=2.0)
    with pytest.raises(ValueError, match="noise_scale must be in \\[0, 1\\], got -0.5"):
        PolicyConfig(noise_scale=-0.5)
