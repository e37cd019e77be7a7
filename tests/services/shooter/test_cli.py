"""``skillshot eval`` / ``skillshot shoot``: argument checks and bounded failures (no stack needed).

The working paths run for real in the tiny improve test (eval on its final checkpoint) and in
the container suite (``skillshot shoot`` on a containerised stack, a sim killed mid-rollout).
"""

import argparse
import subprocess
import sys
import time

import pytest

from services.shooter.cli import _seed_list, eval_main


def test_seed_ranges_parse():
    assert _seed_list("0-3,7") == [0, 1, 2, 3, 7]
    assert _seed_list("5") == [5]
    for bad in ("", "a-b", "-1", "3,,4"):
        with pytest.raises(argparse.ArgumentTypeError, match="seeds"):
            _seed_list(bad)


def test_eval_needs_exactly_one_of_checkpoint_or_connect(capsys):
    with pytest.raises(SystemExit) as exc:
        eval_main(["--task", "drawer"])
    assert exc.value.code == 2 and "exactly one of --checkpoint" in capsys.readouterr().err


def test_eval_of_a_corrupt_checkpoint_names_it(tmp_path, capsys):
    bad = tmp_path / "policy-x"
    bad.mkdir()
    (bad / "meta.json").write_text("{not json")
    assert eval_main(["--checkpoint", str(bad), "--task", "drawer", "--episodes", "1"]) == 1
    err = capsys.readouterr().err
    assert "skillshot eval:" in err and str(bad) in err


def test_shoot_without_a_shooter_fails_within_bounded_time(processes, run_id, port):
    processes.service("services.router", run_id, port)
    started = time.monotonic()
    out = subprocess.run([sys.executable, "-m", "shared.cli", "shoot", "--connect", f"tcp/127.0.0.1:{port}",
                          "--run-id", run_id, "--seeds", "0", "--timeout", "5"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 1, out.stderr
    assert "ServiceUnavailable" in out.stderr and "shooter" in out.stderr
    assert time.monotonic() - started < 30


def test_eval_refuses_a_negative_n_exec(capsys):
    with pytest.raises(SystemExit) as exc:
        eval_main(["--checkpoint", "x", "--task", "drawer", "--n-exec", "-1"])
    assert exc.value.code == 2 and "--n-exec must be >= 1" in capsys.readouterr().err
