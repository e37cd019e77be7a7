"""A skill library of one model per skill: training, routing, checkpoints, fine-tuning."""

import json

import numpy as np
import pytest

from services.learning import CheckpointError, SkillLibrary, load_checkpoint
from services.learning.skillset import SkillSet
from services.trainer.data import DataPart
from services.trainer.jobs import TrainJob, run
from shared.dataset import DatasetWriter
from sim.env import Env
from sim.experts.rollout import run_skill_demo
from sim.features import build_features, frame_from

QUICK = {"steps": 8, "batch_size": 16, "warmup_steps": 2, "progress": False, "num_threads": 1, "log_every": 4}
LIBRARY = {"pick_red": "pick up the red cube", "place_red_on_green": "place the red cube on top of the green cube"}


@pytest.fixture(scope="module")
def skill_demos(tmp_path_factory):
    """Two skill demos of each of Stack-3's first two stages, labelled with the stage's description."""
    root = tmp_path_factory.mktemp("skill_demos")
    env = Env("stack3", cameras=())
    writer = DatasetWriter.create(root / "skills", fps=10, features=build_features(env.task, (), (96, 96)))
    for stage_index, description in enumerate(LIBRARY.values()):
        for seed in (1, 2):
            frames = []
            run_skill_demo(env, stage_index, seed, on_frame=lambda o, a, s, out=frames: out.append((o, a, s)),
                           hold_steps=2)
            writer.begin_episode(task=description, kind="skill-demo")
            for obs, action, stage in frames[:30]:
                writer.add_frame(frame_from(obs, action, stage, "expert"))
            writer.commit_episode(outcome={"success": True, "progress": 1.0, "failure_events": []})
    writer.close()
    env.close()
    return str(root / "skills")


def _observation(seed: int = 3):
    env = Env("stack3", cameras=())
    obs, _ = env.reset(seed=seed)
    env.close()
    return obs


def test_per_skill_job_trains_one_member_per_skill_and_routes_by_description(skill_demos, tmp_path):
    result = run(TrainJob(kind="skill", data=(DataPart(skill_demos),), out=str(tmp_path), skills=LIBRARY,
                          per_skill=True, train=QUICK, model={"text_encoder": "hashed"}))
    loaded = load_checkpoint(result.checkpoint_path, kind="skill")
    assert isinstance(loaded, SkillSet) and loaded.skills == LIBRARY
    assert loaded.checkpoint_id == result.checkpoint_id and result.losses
    obs, noise = _observation(), np.random.default_rng(0).standard_normal((2, 16, 7)).astype(np.float32)
    batch = loaded.sample_batch([{**obs, "instruction": d} for d in LIBRARY.values()], noise)
    for i, name in enumerate(LIBRARY):  # each row came from that skill's own member, as if asked alone
        alone = loaded.members[name].sample_batch([{**obs, "instruction": LIBRARY[name]}], noise[i:i + 1])[0]
        np.testing.assert_allclose(batch[i], alone, rtol=0, atol=1e-6)
        np.testing.assert_allclose(SkillLibrary(loaded).sample(name, obs, noise[i]), alone, rtol=0, atol=1e-6)
    # the two members are different networks, so the same noise gives different chunks
    assert not np.allclose(batch[0], batch[1])
    # the trained set and its reloaded checkpoint act the same
    np.testing.assert_allclose(result.model.sample_batch([{**obs, "instruction": LIBRARY["pick_red"]}], noise[:1]),
                               batch[:1], rtol=0, atol=1e-6)
    with pytest.raises(KeyError, match="no skill of this library is described as 'fly'"):
        loaded.sample_batch([{**obs, "instruction": "fly"}])
    with pytest.raises(KeyError, match="unknown skill 'fly'"):
        loaded.for_skill("fly")


def test_fine_tuning_a_skill_set_tunes_members_with_data_and_keeps_the_others(skill_demos, tmp_path):
    first = run(TrainJob(kind="skill", data=(DataPart(skill_demos),), out=str(tmp_path), skills=LIBRARY,
                         per_skill=True, train=QUICK, model={"text_encoder": "hashed"}))
    parent = load_checkpoint(first.checkpoint_path, kind="skill")
    only_pick = DataPart(skill_demos, episodes=(0, 1))  # the two pick_red demos
    child = run(TrainJob(kind="skill", data=(only_pick,), out=str(tmp_path), parent=str(first.checkpoint_path),
                         train=QUICK))
    tuned = load_checkpoint(child.checkpoint_path, kind="skill")
    assert tuned.parent_checkpoint_id == parent.checkpoint_id
    assert tuned.members["pick_red"].parent_checkpoint_id == parent.members["pick_red"].checkpoint_id
    kept, before = tuned.members["place_red_on_green"], parent.members["place_red_on_green"]
    assert kept.parent_checkpoint_id == before.checkpoint_id  # a copy, and its history goes with it
    assert kept.checkpoint_meta["step"] == before.checkpoint_meta["step"] == QUICK["steps"]
    assert kept.checkpoint_meta["dataset"] == before.checkpoint_meta["dataset"]
    assert tuned.checkpoint_meta["extra"]["trained"] == ["pick_red"]
    obs, noise = _observation(), np.zeros((1, 16, 7), np.float32)
    place = {**obs, "instruction": LIBRARY["place_red_on_green"]}
    np.testing.assert_array_equal(tuned.sample_batch([place], noise), parent.sample_batch([place], noise))
    pick = {**obs, "instruction": LIBRARY["pick_red"]}
    assert not np.allclose(tuned.sample_batch([pick], noise), parent.sample_batch([pick], noise))
    with pytest.raises(ValueError, match="no demonstration in the training mix is labelled 'pick up the blue cube'"):
        run(TrainJob(kind="skill", data=(only_pick,), out=str(tmp_path), parent=str(first.checkpoint_path),
                     train=QUICK, skills={"pick_blue": "pick up the blue cube"}))


def test_a_corrupt_member_or_a_bad_set_is_refused_by_name(skill_demos, tmp_path):
    result = run(TrainJob(kind="skill", data=(DataPart(skill_demos),), out=str(tmp_path), skills=LIBRARY,
                          per_skill=True, train=QUICK, model={"text_encoder": "hashed"}))
    with pytest.raises(ValueError, match="noise must be"):
        result.model.sample_batch([{**_observation(), "instruction": LIBRARY["pick_red"]}] * 2,
                                  np.zeros((1, 16, 7), np.float32))
    from services.learning import TrainConfig, train
    from services.trainer.data import policy_windows
    windows, _ = policy_windows([DataPart(skill_demos)], horizon=16, images=False)
    with pytest.raises(ValueError, match="is a skill set: fine-tune it member by member"):
        train(windows, TrainConfig(**QUICK), tmp_path, kind="skill", parent=result.checkpoint_path)
    with pytest.raises(ValueError, match="no demonstration in the training mix is labelled 'pick up the blue cube'"):
        run(TrainJob(kind="skill", data=(DataPart(skill_demos),), out=str(tmp_path), per_skill=True, train=QUICK,
                     skills={**LIBRARY, "pick_blue": "pick up the blue cube"}, model={"text_encoder": "hashed"}))
    with pytest.raises(ValueError, match="skills of one set need their own descriptions"):
        run(TrainJob(kind="skill", data=(DataPart(skill_demos),), out=str(tmp_path), per_skill=True, train=QUICK,
                     skills={**LIBRARY, "pick_red_again": LIBRARY["pick_red"]}, model={"text_encoder": "hashed"}))
    with pytest.raises(ValueError, match="per_skill is for skill libraries"):
        TrainJob(kind="policy", data=(DataPart(skill_demos),), out=str(tmp_path), per_skill=True)

    member = result.checkpoint_path / result.model.checkpoint_meta["members"]["place_red_on_green"]
    weights = member / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[:-16])
    with pytest.raises(CheckpointError, match=f"{member.name}.*corrupt"):
        load_checkpoint(result.checkpoint_path, kind="skill")
    with pytest.raises(CheckpointError, match="a 'policy' was asked for"):
        load_checkpoint(result.checkpoint_path, kind="policy")
    meta_path = result.checkpoint_path / "meta.json"
    meta = json.loads(meta_path.read_text())
    meta["members"]["pick_red"] = ""
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="member 'pick_red' has a bad directory name ''"):
        load_checkpoint(result.checkpoint_path, kind="skill")


def test_skill_inputs_mask_the_objects_a_member_does_not_need(skill_demos, tmp_path):
    inputs = {"pick_red": ("red",)}
    result = run(TrainJob.from_dict(json.loads(json.dumps(TrainJob(
        kind="skill", data=(DataPart(skill_demos),), out=str(tmp_path), skills=LIBRARY, per_skill=True,
        skill_inputs=inputs, train=QUICK, model={"text_encoder": "hashed"}).to_dict()))))
    loaded = load_checkpoint(result.checkpoint_path, kind="skill")
    pick, place = (loaded.members[name].config for name in LIBRARY)
    # Stack-3's layout: green, red, blue, nine features each; only red's (9-17) and its position are read
    assert pick.masked_objects == tuple(range(9)) + tuple(range(18, 27)) and pick.relative_positions == (9,)
    assert place.masked_objects == () and place.relative_positions == (0, 9, 18)
    obs = _observation()
    moved = {**obs, "state": {**obs["state"], "objects": obs["state"]["objects"].copy()}}
    moved["state"]["objects"][[0, 1, 18, 19]] += 0.05  # the green and blue cubes move, red stays
    noise = np.random.default_rng(0).standard_normal((1, 16, 7)).astype(np.float32)
    member = loaded.members["pick_red"]
    np.testing.assert_array_equal(member.sample_batch([{**obs, "instruction": LIBRARY["pick_red"]}], noise),
                                  member.sample_batch([{**moved, "instruction": LIBRARY["pick_red"]}], noise))
    other = loaded.members["place_red_on_green"]
    assert not np.array_equal(other.sample_batch([{**obs, "instruction": LIBRARY["place_red_on_green"]}], noise),
                              other.sample_batch([{**moved, "instruction": LIBRARY["place_red_on_green"]}], noise))


@pytest.mark.parametrize("change, problem", [
    ({"per_skill": False}, "skill_inputs needs per_skill"),
    ({"skill_inputs": {"pick_blue": ("blue",)}}, r"lacks: \['pick_blue'\]"),
    ({"skill_inputs": {"pick_red": ()}}, r"no object to skill\(s\) \['pick_red'\]"),
])
def test_skill_inputs_are_checked(skill_demos, tmp_path, change, problem):
    job = {"kind": "skill", "data": (DataPart(skill_demos),), "out": str(tmp_path), "skills": LIBRARY,
           "per_skill": True, "skill_inputs": {"pick_red": ("red",)}}
    with pytest.raises(ValueError, match=problem):
        TrainJob(**{**job, **change})


def test_skill_inputs_naming_an_object_the_data_lacks_fail_before_training(skill_demos, tmp_path):
    with pytest.raises(ValueError, match=r"no object-state feature of \['purple'\]"):
        run(TrainJob(kind="skill", data=(DataPart(skill_demos),), out=str(tmp_path), skills=LIBRARY,
                     per_skill=True, skill_inputs={"pick_red": ("purple",)}, train=QUICK,
                     model={"text_encoder": "hashed"}))
