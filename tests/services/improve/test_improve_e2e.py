"""A tiny `skillshot improve` for real: every service a process on loopback, 2 rounds, killed and resumed
(on two robots: the resume deals the rounds' rollouts and evaluations between two sim + shooter pairs)."""

import json
import signal

import numpy as np
import pytest

from shared.dataset import DatasetReader, validate

TINY = ["--task", "drawer", "--rounds", "2", "--demos", "2", "--skill-demos", "2", "--labelled-rollouts", "3",
        "--rollouts", "2", "--eval-episodes", "2", "--policy-steps", "20", "--skill-steps", "20",
        "--value-steps", "20", "--finetune-steps", "10", "--batch-size", "32", "--threads", "1"]


@pytest.mark.timeout(1200)
def test_tiny_improve_survives_a_kill_and_resumes_to_a_valid_report(processes, tmp_path):
    out = tmp_path / "run"
    args = ["-m", "shared.cli", "improve", *TINY, "--out", str(out)]
    first = processes.start(*args)
    processes.wait_for_line(first, "[eval0] done", timeout=900)
    first.send_signal(signal.SIGKILL)  # mid-run: round 0 has begun; its services die with it
    first.wait()
    state = json.loads((out / "state.json").read_text())
    assert "eval0" in state["phases"] and len(state["rounds"]) < 2

    second = processes.start(*args, "--robots", "2")
    assert second.wait(timeout=900) == 0, processes.text(second)
    log = processes.text(second)
    assert "[policy0]" not in log  # finished phases are not redone
    results = json.loads((out / "results.json").read_text())
    assert [r["round"] for r in results["rounds"]] == ["initial", 0, 1]
    for row in results["rounds"]:
        assert 0.0 <= row["eval"]["success"]["mean"] <= 1.0 and row["eval"]["success"]["n"] == 2
    for row in results["rounds"][1:]:
        statuses = row["statuses"]
        assert sum(statuses.values()) == 2
        # every rollout that was not discarded ended with the judge's completion check (with ground truth)
        assert row["audit"]["completion_checks"] >= statuses["complete"] + statuses["incomplete"]
    resumed = json.loads((out / "state.json").read_text())["rounds"][-1]
    assert resumed["collect"]["robots"] == 2
    assert sorted(r["robot"] for r in resumed["collect"]["rollouts"]) == ["r0", "r1"]
    assert [e["robot"] for e in resumed["eval"]["episodes"]] == ["r0", "r1"]  # one evaluation episode each
    report = (out / "report.md").read_text()
    assert "| initial |" in report and "Audit against sim ground truth" in report
    assert "time goes (ms per executed action)" in report
    assert (out / "unaided.png").stat().st_size > 0
    for dataset in sorted((out / "datasets" / "improve").glob("round-*/r*")):
        if (dataset / "meta" / "info.json").exists():  # rollouts that were all discarded leave none
            assert validate(dataset).ok
            reader = DatasetReader(dataset)
            for index in range(len(reader.episodes)):
                frames = reader.load_episode(index, images=False)
                # skill frames come unscored from the sim and take the critic's check from the verify event
                assert np.isfinite(frames["value"][frames["intervention"]]).all()

    # `skillshot eval` of the final checkpoint, in-process on the same evaluation scenes
    final = results["rounds"][-1]["checkpoint"]
    evaluation = processes.start("-m", "shared.cli", "eval", "--checkpoint", final["path"], "--task", "drawer",
                                 "--episodes", "1", "--out", str(tmp_path / "eval"))
    assert evaluation.wait(timeout=300) == 0, processes.text(evaluation)
    scored = json.loads((tmp_path / "eval" / "eval.json").read_text())
    assert scored["policy"] == final["checkpoint_id"] and scored["success"]["n"] == 1
    assert scored["episodes"][0]["seed"] == results["rounds"][-1]["eval"]["episodes"][0]["seed"]
