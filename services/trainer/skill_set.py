"""Training a skill library of one model per skill (``services.learning.skillset``) from a :class:`TrainJob`.

Each member trains on the demonstrations whose instruction is its description, from every dataset of the mix
(so two tasks' "pick up the red cube" demonstrations train one member), with the job's training config. A
fine-tune of a skill set fine-tunes each member that has data in the new mix from the parent's member, keeps
a member with none as it was, and trains a skill the job adds from scratch in the members' model config.
"""

from __future__ import annotations

import dataclasses
from collections import Counter, defaultdict
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from services.trainer.data import DataPart, policy_windows
from shared.dataset import DatasetReader


def parts_for(parts: Sequence[DataPart], description: str) -> list[DataPart]:
    """The mix restricted to the episodes labelled ``description`` (parts without one are left out)."""
    out = []
    for part in parts:
        episodes = DatasetReader(part.path).episodes
        chosen = tuple(i for i, ep in enumerate(episodes) if ep.get("task") == description and part.keeps(i, ep))
        if chosen:  # an empty ``episodes`` would mean every episode
            out.append(dataclasses.replace(part, episodes=chosen))
    return out


def run_skill_set(job: Any, horizon: int, images: bool, config: Any, fresh_config: Callable[[Any, Any], Any],
                  dataset_hash: str):
    """Train or fine-tune every member; write the set as one checkpoint. Returns a ``TrainResult`` whose losses
    are the members' mean at each logged step."""
    from services.learning import TrainResult, load_checkpoint
    from services.learning.checkpoint import CheckpointInfo, save_skill_set
    from services.learning.config import object_inputs
    from services.learning.skillset import SkillSet
    from services.learning.train import fit

    parent = load_checkpoint(job.parent, kind="skill") if job.parent is not None else None
    if parent is not None and not isinstance(parent, SkillSet):
        raise ValueError(f"{job.parent} is one multi-skill model, not a skill set")
    library: dict[str, str] = {**(parent.skills if parent is not None else {}), **job.skills}
    shared = sorted(d for d, n in Counter(library.values()).items() if n > 1)
    if shared:
        raise ValueError(f"skills of one set need their own descriptions; shared: {shared}")
    inherited = set(parent.members) if parent is not None else set()
    mixes = {name: parts_for(job.data, description) for name, description in library.items()}
    trained = sorted(name for name, parts in mixes.items() if parts)
    missing = sorted(set(library) - set(trained) - inherited)
    if missing:  # before any training: a library with a skill nothing demonstrates is a wrong config
        raise ValueError("no demonstration in the training mix is labelled "
                         + ", ".join(f"{library[n]!r} (skill {n!r})" for n in missing))
    objects_names: tuple[str, ...] = ()
    if job.skill_inputs:  # a wrong object fails here, before any member trains
        state = DatasetReader(job.data[0].path).features.get("observation.environment_state")
        objects_names = tuple((state or {}).get("names") or ())
        for objects in job.skill_inputs.values():
            object_inputs(objects_names, objects, ())
    members, infos = {}, {}
    for name, description in library.items():
        parts, kept = mixes[name], name in inherited
        if not parts:
            members[name], infos[name] = parent.members[name], _kept(parent.members[name])
            continue
        windows, reader = policy_windows(parts, horizon, images)
        member_parent = Path(job.parent) / parent.checkpoint_meta["members"][name] if kept else None
        model_config = None if kept else (parent.config if parent is not None else fresh_config(job, reader))
        if not kept and name in job.skill_inputs:
            model_config = dataclasses.replace(model_config, **object_inputs(
                objects_names, job.skill_inputs[name], model_config.relative_positions))
        print(f"skill {name}: {len(windows)} windows from {sum(len(p.episodes) for p in parts)} episodes", flush=True)
        members[name], infos[name] = fit(
            windows, config, kind="skill", model_config=model_config, parent=member_parent,
            stats=None if kept else reader.stats, model_extra={"skills": {name: description}},
            dataset_ids=[p.path for p in job.data], dataset_hash=dataset_hash)
    skills = SkillSet(members)
    skills.parent_checkpoint_id = parent.checkpoint_id if parent is not None else None
    losses = _mean_losses([infos[name].losses for name in trained])
    speeds = [infos[name].extra["samples_per_second"] for name in trained]
    speed = float(np.mean(speeds)) if speeds else 0.0
    info = CheckpointInfo(step=max(info.step for info in infos.values()), losses=losses,
                          dataset_ids=[p.path for p in job.data], dataset_hash=dataset_hash,
                          train_config=config.to_dict(), extra={"samples_per_second": speed, "trained": trained})
    path = save_skill_set(skills, job.out, info, infos)
    return TrainResult(checkpoint_path=path, checkpoint_id=path.name, losses=losses, model=skills,
                       samples_per_second=speed)


def _kept(member: Any) -> Any:
    """The provenance of a member carried over unchanged: its own, with itself as the new copy's parent."""
    from services.learning.checkpoint import CheckpointInfo

    member.parent_checkpoint_id = member.checkpoint_id
    return CheckpointInfo.of(member.checkpoint_meta or {})


def _mean_losses(histories: Sequence[Sequence[tuple[int, float]]]) -> list[tuple[int, float]]:
    by_step: dict[int, list[float]] = defaultdict(list)
    for history in histories:
        for step, value in history:
            by_step[int(step)].append(float(value))
    return [(step, float(np.mean(values))) for step, values in sorted(by_step.items())]
