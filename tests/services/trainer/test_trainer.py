"""Training jobs on real datasets: data mixes, retention, fine-tuning, CLI and the service."""

import json
import subprocess
import sys

import numpy as np
import pytest

from services.learning import load_checkpoint
from services.learning.checkpoint import read_metadata
from services.learning.features import VALUE_TARGET
from services.trainer.data import DataPart, policy_windows, value_training_windows
from services.trainer.jobs import TrainJob, run
from shared.bus import Bus, BusConfig
from shared.messages import CheckpointAnnouncement, Command, Reply

QUICK = {"steps": 12, "batch_size": 16, "warmup_steps": 2, "progress": False, "num_threads": 1, "log_every": 4}


def test_retention_keeps_exactly_the_accepted_repairs_of_complete_rollouts(datasets):
    windows, _ = policy_windows([DataPart(datasets["d0"]), DataPart(datasets["r0"], take="repairs", weight=2.0)],
                                horizon=16, images=False)
    sources = windows.sources
    assert (sources == 0).sum() == 80  # two 40-frame demos: every frame
    assert (sources == 1).sum() == 10  # frames 10-19 of the complete rollout only
    repair = [windows[i] for i in np.flatnonzero(sources == 1)]
    assert [w["frame_index"] for w in repair] == list(range(10, 20))
    assert all(w["task"].startswith("stack the red cube") for w in repair)  # relabelled with the instruction
    assert all(w["action_is_pad"][20 - w["frame_index"]:].all() for w in repair)  # chunk stops at handback
    weights = windows.sample_weights  # the union, each repair window counted twice (weight 2)
    assert weights[sources == 1].sum() == pytest.approx(2 * 10 / 80 * weights[sources == 0].sum())


def test_fresh_policy_then_fine_tune_from_parent(datasets, tmp_path):
    first = run(TrainJob(kind="policy", data=(DataPart(datasets["d0"]),), out=str(tmp_path), train=QUICK,
                         model={"text_encoder": "hashed"}))
    policy = load_checkpoint(first.checkpoint_path, kind="policy")
    assert policy.spec.proprio_dim == 9 and policy.spec.objects_dim == 27
    child = run(TrainJob(kind="policy", data=(DataPart(datasets["d0"]), DataPart(datasets["r0"], take="repairs")),
                         out=str(tmp_path), parent=str(first.checkpoint_path), train=QUICK))
    assert child.model.parent_checkpoint_id == first.checkpoint_id
    meta = read_metadata(child.checkpoint_path)
    assert meta["parent_checkpoint_id"] == first.checkpoint_id
    assert meta["dataset"]["ids"] == [datasets["d0"], datasets["r0"]] and meta["dataset"]["hash"]


def test_fresh_skills_ignore_the_gripper_width_unless_told(datasets, tmp_path):
    from services.trainer.jobs import proprio_indices

    skills = {"pick": "pick up the red cube"}
    assert proprio_indices(("width", 2), ("ee_x", "ee_y", "ee_z", "ee_rx", "ee_ry", "ee_rz", "width")) == (6, 2)
    with pytest.raises(ValueError, match="no proprio feature 'grip'"):
        proprio_indices(("grip",), ("ee_x", "width"))
    quick = {**QUICK, "steps": 2}
    skill = run(TrainJob(kind="skill", data=(DataPart(datasets["d0"]),), out=str(tmp_path), train=quick,
                         model={"text_encoder": "hashed"}, skills=skills))
    assert skill.model.config.masked_proprio == (6,)
    seen = run(TrainJob(kind="skill", data=(DataPart(datasets["d0"]),), out=str(tmp_path), train=quick,
                        model={"text_encoder": "hashed", "masked_proprio": []}, skills=skills))
    assert seen.model.config.masked_proprio == ()
    policy = run(TrainJob(kind="policy", data=(DataPart(datasets["d0"]),), out=str(tmp_path), train=quick,
                          model={"text_encoder": "hashed"}))
    assert policy.model.config.masked_proprio == ()
    assert load_checkpoint(skill.checkpoint_path, kind="skill").config.masked_proprio == (6,)


def test_value_model_trains_on_labelled_failures(datasets, tmp_path):
    windows, _ = value_training_windows([DataPart(datasets["r0"])], horizon=16, images=False)
    targets = windows.arrays[VALUE_TARGET]
    assert (targets < 0).any() and (targets > 0).any()
    result = run(TrainJob(kind="value", data=(DataPart(datasets["r0"]),), out=str(tmp_path), train=QUICK,
                          model={"text_encoder": "hashed"}))
    assert load_checkpoint(result.checkpoint_path, kind="value").kind == "value"


@pytest.mark.parametrize("job,problem", [
    (dict(kind="policy", data=(), out="x"), "at least one dataset"),
    (dict(kind="teleport", data=(DataPart("x"),), out="x"), "kind"),
    (dict(kind="policy", data=(DataPart("/nonexistent"),), out="x"), "does not exist"),
    (dict(kind="skill", data=None, out="x"), "needs its skills"),
])
def test_bad_jobs_are_refused_clearly(datasets, job, problem):
    if job["data"] is None:
        job["data"] = (DataPart(datasets["d0"]),)
    with pytest.raises(ValueError, match=problem):
        TrainJob(**job)


def test_cli_trains_and_prints_the_checkpoint(datasets, tmp_path):
    out = subprocess.run([sys.executable, "-m", "shared.cli", "train", "--kind", "skill", "--data", datasets["d0"],
                          "--out", str(tmp_path), "--steps", "5", "--batch-size", "8", "--threads", "1",
                          "--skill", "pick_red=pick up the red cube"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout.strip().splitlines()[-1])
    assert load_checkpoint(summary["path"], kind="skill").skills == {"pick_red": "pick up the red cube"}


def test_trainer_service_trains_on_request_and_announces(processes, run_id, port, datasets, tmp_path):
    proc = processes.start("-m", "services.trainer", "--run-id", run_id, "--listen", f"tcp/127.0.0.1:{port}",
                           "--torch-threads", "1")
    processes.wait_for_line(proc, "live on run", timeout=60)
    job = TrainJob(kind="policy", data=(DataPart(datasets["d0"]),), out=str(tmp_path), train=QUICK,
                   model={"text_encoder": "hashed"}, announce="policy/stack3")
    with Bus(BusConfig(connect=(f"tcp/127.0.0.1:{port}",), listen=("tcp/127.0.0.1:0",)), run_id) as bus:
        client = bus.client(bus.keys.service_op("trainer", "0", "train"), Reply, "trainer", timeout=300)
        assert client.wait_available(10)
        reply = client.call(Command(name="train", args=job.to_dict())).data
        announced = bus.latest_latched(bus.keys.checkpoint("policy/stack3"), CheckpointAnnouncement, timeout=5)
        bad = TrainJob(kind="policy", data=(DataPart(datasets["d0"]),), out=str(tmp_path)).to_dict()
        bad["data"][0]["path"] = "/nonexistent"
        from shared.errors import RemoteError
        with pytest.raises(RemoteError, match="does not exist"):
            client.call(Command(name="train", args=bad))
    assert announced.checkpoint_id == reply["checkpoint_id"] and announced.path == reply["path"]
    assert load_checkpoint(reply["path"], kind="policy").checkpoint_id == reply["checkpoint_id"]


def test_failure_after_the_last_frame_is_dated_to_that_frame():
    from services.trainer.data import failure_steps

    episode = {"length": 450, "failure_events": [{"kind": "stalled", "step": 450}, {"kind": "x", "step": 30}]}
    assert failure_steps(episode) == [30, 449]
