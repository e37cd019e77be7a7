"""Checkpoints: a directory holding ``model.safetensors`` and ``meta.json``, written atomically.

Layout: ``<root>/<checkpoint_id>/{model.safetensors, meta.json}``. Writing goes to a hidden temp directory
beside it, fsyncs both files and the directory, then renames: a reader (or a server hot-reloading on an
announcement) sees either no checkpoint or a complete one, never half of one, even after a crash.

``meta.json`` records everything needed to rebuild and audit the model: kind, model config, normalisation
stats (also in the weights file as buffers), dataset ids and hash, step, loss history, parent checkpoint,
creation time, and the SHA-256 of the weights file, which is how a garbled (not just truncated) weights file
is caught. Every way a checkpoint can be unusable raises :class:`CheckpointError` saying what is wrong.
"""

from __future__ import annotations

import hashlib
import json
import os
import secrets
import shutil
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file

from services.learning.base import LearnedModel
from services.learning.policy import FlowPolicy, SkillModel
from services.learning.skillset import SkillSet
from services.learning.text import TextTable
from services.learning.value import ValueModel
from shared.dataset.layout import fsync_dir, fsync_file
from shared.errors import SkillshotError

FORMAT_VERSION = 1
WEIGHTS_FILE = "model.safetensors"
META_FILE = "meta.json"
SKILL_SET_LAYOUT = "skill_set"  # meta.json "layout" of a skill library of one checkpoint per skill
# The text table travels in the weights file under this name; its strings are in the metadata.
TEXT_TENSOR = "text_table.embeddings"

MODEL_KINDS: dict[str, type[LearnedModel]] = {cls.kind: cls for cls in (FlowPolicy, SkillModel, ValueModel)}


class CheckpointError(SkillshotError, ValueError):
    """A checkpoint is missing, corrupt, or does not match what it claims to be (or what was asked for)."""

    def __init__(self, path: Path | str, problem: str):
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"checkpoint {self.path}: {problem}")


@dataclass
class CheckpointInfo:
    """Provenance a training run supplies; the rest of the metadata comes from the model itself."""

    step: int = 0
    losses: Sequence[tuple[int, float]] = ()
    dataset_ids: Sequence[str] = ()
    dataset_hash: str | None = None
    train_config: Mapping[str, Any] | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def of(cls, meta: Mapping[str, Any]) -> CheckpointInfo:
        """The provenance a checkpoint's ``meta.json`` recorded (what ``_provenance`` wrote)."""
        dataset = meta.get("dataset") or {}
        return cls(step=int(meta.get("step", 0)), losses=[tuple(x) for x in meta.get("losses", [])],
                   dataset_ids=dataset.get("ids", ()), dataset_hash=dataset.get("hash"),
                   train_config=meta.get("train_config"), extra=dict(meta.get("extra", {})))


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _tensors_to_save(model: LearnedModel) -> dict[str, torch.Tensor]:
    tensors = {name: value.detach().cpu().contiguous().clone() for name, value in model.state_dict().items()}
    tensors[TEXT_TENSOR] = model.text_table.state()[1].contiguous()
    return tensors


def _new_id(kind: str) -> tuple[str, datetime]:
    created = datetime.now(UTC)
    return f"{kind}-{created:%Y%m%dT%H%M%S%f}-{secrets.token_hex(3)}", created


def _publish(tmp: Path, root: Path, checkpoint_id: str) -> Path:
    """fsync the finished temp directory, then rename it into place: readers see all of it or nothing."""
    for name in (WEIGHTS_FILE, META_FILE):
        if (tmp / name).exists():
            fsync_file(tmp / name)
    fsync_dir(tmp)
    final = root / checkpoint_id
    os.rename(tmp, final)
    fsync_dir(root)
    return final


def _provenance(info: CheckpointInfo) -> dict[str, Any]:
    return {"dataset": {"ids": list(info.dataset_ids), "hash": info.dataset_hash}, "step": info.step,
            "losses": [[int(s), float(v)] for s, v in info.losses],
            "train_config": dict(info.train_config) if info.train_config is not None else None,
            "extra": dict(info.extra)}


def _write(target: Any, root: Path | str, fill: Callable[[Path, dict[str, Any]], dict[str, Any]]) -> Path:
    """Make a new checkpoint of ``target`` (a model or a skill set) under ``root``: ``fill(tmp, header)`` writes
    its files into the temp directory and returns the metadata to add to the header; then it is published."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    checkpoint_id, created = _new_id(target.kind)
    tmp = root / f".tmp-{checkpoint_id}"
    tmp.mkdir()
    try:
        meta = {"format_version": FORMAT_VERSION, "checkpoint_id": checkpoint_id,
                "parent_checkpoint_id": target.parent_checkpoint_id, "kind": target.kind,
                "created_at": created.isoformat()}
        meta.update(fill(tmp, meta))
        (tmp / META_FILE).write_text(json.dumps(meta, indent=1))
        final = _publish(tmp, root, checkpoint_id)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    target.checkpoint_id = checkpoint_id
    target.checkpoint_meta = meta
    return final


def save_checkpoint(model: LearnedModel, root: Path | str, info: CheckpointInfo | None = None) -> Path:
    """Write ``model`` as a new checkpoint under ``root``; returns its directory. Sets ``model.checkpoint_id``."""
    info = info or CheckpointInfo()

    def fill(tmp: Path, _header: dict[str, Any]) -> dict[str, Any]:
        tensors = _tensors_to_save(model)
        save_file(tensors, str(tmp / WEIGHTS_FILE))
        texts, _ = model.text_table.state()
        return {"model_config": model.config.to_dict(), "normalization": model.normalizer.as_numpy(),
                "texts": texts, "model_extra": model.extra_metadata(), **_provenance(info),
                "weights_sha256": _sha256(tmp / WEIGHTS_FILE),
                "tensors": {name: list(t.shape) for name, t in tensors.items()}}

    return _write(model, root, fill)


def save_skill_set(skills: SkillSet, root: Path | str, info: CheckpointInfo | None = None,
                   member_infos: Mapping[str, CheckpointInfo] | None = None) -> Path:
    """Write a :class:`SkillSet` as one new checkpoint under ``root`` (its members' checkpoints inside it,
    the whole directory renamed into place at the end); returns its directory and sets its ids."""
    info = info or CheckpointInfo()

    def fill(tmp: Path, _header: dict[str, Any]) -> dict[str, Any]:
        members = {name: save_checkpoint(member, tmp, (member_infos or {}).get(name)).name
                   for name, member in skills.members.items()}
        return {"layout": SKILL_SET_LAYOUT, "members": members, "model_extra": {"skills": skills.skills},
                "model_config": skills.config.to_dict(), **_provenance(info)}

    return _write(skills, root, fill)


def _load_skill_set(path: Path, meta: Mapping[str, Any]) -> SkillSet:
    members = meta.get("members")
    if not isinstance(members, dict) or not members:
        raise CheckpointError(path, "a skill set's meta.json names no members")
    loaded = {}
    for name, directory in members.items():
        if not isinstance(directory, str) or directory in ("", ".", "..") or Path(directory).name != directory:
            raise CheckpointError(path, f"member {name!r} has a bad directory name {directory!r}")
        member = load_checkpoint(path / directory, kind="skill")
        if not isinstance(member, SkillModel):
            raise CheckpointError(path, f"member {name!r} ({directory}) is not a single skill model")
        if set(member.skills) != {name}:
            raise CheckpointError(path, f"member {name!r} ({directory}) holds skills {sorted(member.skills)}")
        loaded[name] = member
    try:
        skills = SkillSet(loaded)
    except ValueError as err:
        raise CheckpointError(path, str(err)) from None
    skills.checkpoint_id = meta.get("checkpoint_id")
    skills.parent_checkpoint_id = meta.get("parent_checkpoint_id")
    skills.checkpoint_meta = dict(meta)
    return skills


def read_metadata(path: Path | str) -> dict[str, Any]:
    """``meta.json`` of a checkpoint directory, or :class:`CheckpointError` if it is missing or not valid JSON."""
    path = Path(path)
    meta_path = path / META_FILE
    if not meta_path.is_file():
        raise CheckpointError(path, f"no {META_FILE} (not a checkpoint directory, or an unfinished write)")
    try:
        meta = json.loads(meta_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise CheckpointError(path, f"{META_FILE} is garbled: {err}") from None
    if not isinstance(meta, dict):
        raise CheckpointError(path, f"{META_FILE} is not a JSON object")
    if meta.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(path, f"format_version {meta.get('format_version')!r}, this code reads {FORMAT_VERSION}")
    return meta


def _check_tensors(path: Path, model: LearnedModel, tensors: Mapping[str, torch.Tensor]) -> None:
    expected = {name: tuple(t.shape) for name, t in model.state_dict().items()}
    missing = sorted(set(expected) - set(tensors))
    unexpected = sorted(set(tensors) - set(expected) - {TEXT_TENSOR})
    if missing:
        raise CheckpointError(path, f"config expects tensors the weights file lacks: {missing[:5]}")
    if unexpected:
        raise CheckpointError(path, f"weights file has tensors the config does not build: {unexpected[:5]}")
    for name, shape in expected.items():
        if tuple(tensors[name].shape) != shape:
            raise CheckpointError(path, f"tensor {name} has shape {tuple(tensors[name].shape)}, config builds {shape}")


def is_skill_set(path: Path | str) -> bool:
    """Whether the checkpoint at ``path`` is a skill set (one checkpoint per skill)."""
    return read_metadata(path).get("layout") == SKILL_SET_LAYOUT


def load_checkpoint(path: Path | str, kind: str | None = None) -> LearnedModel | SkillSet:
    """Rebuild a model from a checkpoint directory, refusing anything inconsistent.

    ``kind`` (``"policy"``, ``"skill"``, ``"value"``), if given, must match the checkpoint's. The returned
    model is in eval mode, with ``checkpoint_id``, ``parent_checkpoint_id`` and ``checkpoint_meta`` set. A
    skill library saved as a skill set comes back as a :class:`SkillSet` (the same interface as a
    :class:`SkillModel`).
    """
    path = Path(path)
    meta = read_metadata(path)
    stored_kind = meta.get("kind")
    if stored_kind not in MODEL_KINDS:
        raise CheckpointError(path, f"unknown model kind {stored_kind!r} (known: {sorted(MODEL_KINDS)})")
    if kind is not None and stored_kind != kind:
        raise CheckpointError(path, f"is a {stored_kind!r} checkpoint, a {kind!r} was asked for")
    layout = meta.get("layout")
    if layout == SKILL_SET_LAYOUT and stored_kind == "skill":
        return _load_skill_set(path, meta)
    if layout is not None:
        raise CheckpointError(path, f"unknown layout {layout!r} for a {stored_kind!r} checkpoint")
    weights_path = path / WEIGHTS_FILE
    if not weights_path.is_file():
        raise CheckpointError(path, f"no {WEIGHTS_FILE}")
    if _sha256(weights_path) != meta.get("weights_sha256"):
        raise CheckpointError(path, f"{WEIGHTS_FILE} is corrupt: its SHA-256 does not match the metadata "
                                    f"(truncated or modified after writing)")
    try:
        tensors = load_file(str(weights_path))
    except Exception as err:  # noqa: BLE001 -- safetensors raises several types for a bad file
        raise CheckpointError(path, f"{WEIGHTS_FILE} cannot be read: {err}") from None
    cls = MODEL_KINDS[stored_kind]
    try:
        config = cls.config_class.from_dict(meta["model_config"])
        model = cls.from_parts(config, meta.get("model_extra") or {})
    except (KeyError, TypeError, ValueError) as err:
        raise CheckpointError(path, f"model_config does not build a {stored_kind}: {err}") from None
    _check_tensors(path, model, tensors)
    texts = meta.get("texts") or []
    embeddings = tensors.get(TEXT_TENSOR, torch.zeros(0, config.text_dim))
    if tuple(embeddings.shape) != (len(texts), config.text_dim):
        raise CheckpointError(path, f"text table has shape {tuple(embeddings.shape)} for {len(texts)} strings "
                                    f"of width {config.text_dim}")
    model.load_state_dict({k: v for k, v in tensors.items() if k != TEXT_TENSOR}, strict=True)
    model.text_table = TextTable(config.text_encoder, config.text_dim,
                                 {text: embeddings[i].numpy() for i, text in enumerate(texts)})
    model.checkpoint_id = meta.get("checkpoint_id")
    model.parent_checkpoint_id = meta.get("parent_checkpoint_id")
    model.checkpoint_meta = meta
    return model.eval()
