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
