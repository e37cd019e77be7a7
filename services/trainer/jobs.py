"""A training job: what to train, on which data mix, from which parent. JSON in, checkpoint out.

The same :class:`TrainJob` runs from ``skillshot train`` and from a ``train`` request to the
trainer service, so both paths train identically. Dimensions of a fresh model (proprio,
object state, cameras, image size) are read off the data; ``model`` overrides the rest of
its config (``obs_mode``, widths, ...).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import Any

from services.trainer.data import DataPart, policy_windows, value_training_windows

KINDS = ("policy", "skill", "value")
# Proprio inputs a fresh skill reads as zero unless the job's model says otherwise (ModelConfig.masked_proprio).
# The commanded width: from the task policy's failure states (fingers half closed beside a cube) a skill that
# sees the width keeps closing. Measured on Stack-3 (stack3-8k-default's initial policy and value model, 40
# round-0 shooting rollouts, two training seeds): repairs accepted 0.27 / 0.27 of skill trials with the width,
# 0.44 / 0.41 without; from perturbed starts held 1.00 / 0.82 / 0.80 / 0.82 -> 0.97 / 0.85 / 0.93 / 1.00.
# Drawer: within seed noise (completed rollouts 18 / 26 of 40 with the width, 18 / 22 without).
SKILL_MASKED_PROPRIO = ("width",)


@dataclasses.dataclass(frozen=True)
class TrainJob:
    """Everything a training run needs; validated on construction."""

    kind: str  # "policy", "skill" or "value"
    data: tuple[DataPart, ...]  # the mix, e.g. D_0 (all) + R_0..R_k (repairs)
    out: str  # checkpoint root directory
    parent: str | None = None  # fine-tune from this checkpoint (keeps its config and stats)
    model: dict[str, Any] = dataclasses.field(default_factory=dict)  # ModelConfig overrides (fresh models)
    train: dict[str, Any] = dataclasses.field(default_factory=dict)  # TrainConfig fields (steps, lr, seed...)
    skills: dict[str, str] = dataclasses.field(default_factory=dict)  # skill name -> description (kind skill)
    # kind skill, fresh: one model per skill (a SkillSet: services/learning/skillset.py) instead of one model
    # conditioned on every description. A fine-tune keeps its parent's layout.
    per_skill: bool = False
    # kind skill, fresh, per_skill: skill name -> the objects whose state that member reads (object-state
    # features named <object>_<field>; ModelConfig.masked_objects); a skill not named reads every object.
    skill_inputs: dict[str, tuple[str, ...]] = dataclasses.field(default_factory=dict)
    announce: str = ""  # model name to announce the checkpoint under, e.g. policy/stack3

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"kind {self.kind!r} must be one of {KINDS}")
        if not self.data:
            raise ValueError("a training job needs at least one dataset")
        for part in self.data:
            if not (Path(part.path) / "meta" / "info.json").exists():
                raise ValueError(f"dataset {part.path!r} does not exist (no meta/info.json)")
        if self.parent is not None and self.model:
            raise ValueError("fine-tuning keeps the parent's model config: do not give model overrides too")
        if self.kind == "skill" and self.parent is None and not self.skills:
            raise ValueError("a fresh skill library needs its skills (name -> description)")
        if self.per_skill and self.kind != "skill":
            raise ValueError(f"per_skill is for skill libraries, not a {self.kind!r} model")
        if self.per_skill and self.parent is not None:
            raise ValueError("per_skill chooses a fresh library's layout; a fine-tune keeps its parent's")
        if self.skill_inputs:
            if not self.per_skill:
                raise ValueError("skill_inputs needs per_skill: one model for every skill reads one set of inputs")
            unknown = sorted(set(self.skill_inputs) - set(self.skills))
            if unknown:
                raise ValueError(f"skill_inputs names skills the library lacks: {unknown}")
            empty = sorted(name for name, objects in self.skill_inputs.items() if not objects)
            if empty:
                raise ValueError(f"skill_inputs gives no object to skill(s) {empty}")

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["data"] = [dataclasses.asdict(p) for p in self.data]
        return out

    @classmethod
    def from_dict(cls, raw: dict[str, Any]) -> TrainJob:
        unknown = sorted(set(raw) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            raise ValueError(f"unknown train-job field(s) {unknown}")
        data = tuple(DataPart(**{**p, "kinds": tuple(p.get("kinds", ())), "episodes": tuple(p.get("episodes", ()))})
                     for p in raw.get("data", ()))
        inputs = {name: tuple(objects) for name, objects in raw.get("skill_inputs", {}).items()}
        return cls(**{**raw, "data": data, "skill_inputs": inputs})


def _fresh_config(job: TrainJob, reader: Any) -> Any:
    from services.learning import ModelConfig, ValueModelConfig
    from services.learning.config import relative_position_indices

    features = reader.features
    cameras = tuple(sorted(k.removeprefix("observation.images.") for k in features
                           if k.startswith("observation.images.")))
    dims: dict[str, Any] = {"proprio_dim": features["observation.state"]["shape"][0],
                            "objects_dim": features["observation.environment_state"]["shape"][0]}
    if cameras:
        dims["cameras"] = cameras
        dims["image_size"] = tuple(features[f"observation.images.{cameras[0]}"]["shape"][:2])
    config_cls = ValueModelConfig if job.kind == "value" else ModelConfig
    overrides = {k: tuple(v) if isinstance(v, list) else v for k, v in job.model.items()}
    # objects relative to the gripper: skills by default, and any model asked for TCP-relative chunks
    relative = job.kind == "skill" if job.model.get("relative_actions") is None else job.model["relative_actions"]
    if relative and job.model.get("obs_mode", "state") != "rgb":
        dims["relative_positions"] = relative_position_indices(
            features["observation.environment_state"].get("names") or ())
    proprio_names = features["observation.state"].get("names") or ()
    if "masked_proprio" in overrides:
        overrides["masked_proprio"] = proprio_indices(overrides["masked_proprio"], proprio_names)
    elif job.kind == "skill":  # the default, where the data names the features it masks
        overrides["masked_proprio"] = proprio_indices(
            [name for name in SKILL_MASKED_PROPRIO if name in proprio_names], proprio_names)
    return config_cls(**{**dims, **overrides})


def proprio_indices(entries: Any, names: Any) -> tuple[int, ...]:
    """Proprio feature names (or indices, kept as they are) -> indices into the dataset's proprio layout."""
    entries = (entries,) if isinstance(entries, str | int) else tuple(entries)
    out = []
    for entry in entries:
        if isinstance(entry, str):
            if entry not in names:
                raise ValueError(f"masked_proprio: no proprio feature {entry!r} in this dataset (it has {list(names)})")
            entry = list(names).index(entry)
        out.append(int(entry))
    return tuple(out)


def _uses_images(job: TrainJob) -> bool:
    if job.parent is not None:
        from services.learning.checkpoint import read_metadata

        return read_metadata(job.parent)["model_config"].get("obs_mode", "state") != "state"
    return job.model.get("obs_mode", "state") != "state"


def data_hash(job: TrainJob) -> str:
    """Identifies the data mix: each dataset's info.json (totals change as episodes are added)."""
    digest = hashlib.sha256()
    for part in job.data:
        digest.update(json.dumps(dataclasses.asdict(part), sort_keys=True).encode())
        digest.update((Path(part.path) / "meta" / "info.json").read_bytes())
    return digest.hexdigest()[:16]


def _horizon(job: TrainJob) -> int:
    from services.learning.checkpoint import read_metadata

    if job.parent is not None:
        return int(read_metadata(job.parent)["model_config"].get("horizon", 16))
    return int(job.model.get("horizon", 16))


def _train_config(job: TrainJob):
    from services.learning import TrainConfig

    return TrainConfig(**{k: tuple(tuple(x) for x in v) if k == "source_weights" else v for k, v in job.train.items()})


def run(job: TrainJob):
    """Train; returns services.learning's TrainResult (checkpoint path, id, losses, model)."""
    from services.learning import train
    from services.learning.checkpoint import is_skill_set

    if job.kind == "skill" and (job.per_skill or (job.parent is not None and is_skill_set(job.parent))):
        from services.trainer.skill_set import run_skill_set

        return run_skill_set(job, _horizon(job), _uses_images(job), _train_config(job), _fresh_config, data_hash(job))
    horizon, images = _horizon(job), _uses_images(job)
    if job.kind == "value":
        windows, reader = value_training_windows(job.data, horizon, images)
    else:
        windows, reader = policy_windows(job.data, horizon, images)
    config = _train_config(job)
    fresh = None if job.parent is not None else _fresh_config(job, reader)
    extra = {"skills": job.skills} if job.kind == "skill" and job.skills else None
    return train(windows, config, job.out, kind=job.kind, model_config=fresh, parent=job.parent,
                 stats=None if job.parent is not None else reader.stats, model_extra=extra,
                 dataset_ids=[p.path for p in job.data], dataset_hash=data_hash(job))
