"""One feature vocabulary for training and inference.

Training windows come from the dataset reader under LeRobot feature names; a live observation comes from
the sim as ``{"cameras": {...}, "state": {"proprio", "objects"}}``. :func:`observation_to_features` maps the
latter onto the former, so a model has a single input path (``features -> tensors -> encoder``) and a
trained policy sees at inference exactly the arrays it was trained on.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from shared.errors import WireError

STATE = "observation.state"
OBJECTS = "observation.environment_state"
IMAGE_PREFIX = "observation.images."
TASK = "task"
ACTION = "action"
ACTION_IS_PAD = "action_is_pad"
SOURCE = "source"
# Normalisation stats of action chunks relative to the TCP pose at the chunk's start (relative_actions).
RELATIVE_ACTION = "action.relative"
# Value-model windows add the value target and the proprio observed H steps after the window start.
VALUE_TARGET = "value.target"
POST_CHUNK_STATE = "value.post_chunk_state"


def image_key(camera: str) -> str:
    return IMAGE_PREFIX + camera


def observation_field(feature: str) -> str:
    """Where a feature lives in a sim observation (``observation.state`` -> ``state.proprio``)."""
    if feature.startswith(IMAGE_PREFIX):
        return "cameras." + feature[len(IMAGE_PREFIX):]
    return {STATE: "state.proprio", OBJECTS: "state.objects", TASK: "instruction"}.get(feature, feature)


class SpecMismatch(WireError):
    """An observation or window does not match what the model expects; ``field`` names the offending part.

    A :class:`~shared.errors.WireError` (so a ``ValueError``): a server replies to it as to any request that
    failed validation, with the field.
    """

    def __init__(self, field: str, problem: str):
        super().__init__(problem, field)


@dataclass(frozen=True)
class ObservationSpec:
    """What a model reads: camera image shapes, proprio and object-state lengths, the action chunk shape.

    It is what a server's ``info`` reports and what a request is checked against, so it is plain data.
    """

    cameras: Mapping[str, tuple[int, int, int]]
    proprio_dim: int
    objects_dim: int
    action_dim: int
    horizon: int
    n_action_steps: int

    def to_dict(self) -> dict[str, Any]:
        return {"cameras": {k: list(v) for k, v in self.cameras.items()}, "proprio_dim": self.proprio_dim,
                "objects_dim": self.objects_dim, "action_dim": self.action_dim, "horizon": self.horizon,
                "n_action_steps": self.n_action_steps}

    def check_features(self, features: Mapping[str, Any]) -> None:
        """Raise :class:`SpecMismatch` naming (as the observation field, e.g. ``cameras.wrist``) the first
        feature whose presence, dtype, shape or finiteness is wrong."""
        expected: dict[str, tuple[tuple[int, ...], str]] = {STATE: ((self.proprio_dim,), "float")}
        if self.objects_dim:
            expected[OBJECTS] = ((self.objects_dim,), "float")
        for camera, shape in self.cameras.items():
            expected[image_key(camera)] = (tuple(shape), "uint8")
        for name, (shape, kind) in expected.items():
            # Both names: the observation field a client sent and the dataset feature it trains as.
            field, label = observation_field(name), f"({name})"
            if name not in features:
                raise SpecMismatch(field, f"{label} missing (expected {kind} array of shape {shape})")
            value = np.asarray(features[name])
            if value.shape != shape:
                raise SpecMismatch(field, f"{label} shape {value.shape} != expected {shape}")
            if kind == "uint8" and value.dtype != np.uint8:
                raise SpecMismatch(field, f"{label} dtype {value.dtype} != uint8")
            if kind == "float":
                if not np.issubdtype(value.dtype, np.floating):
                    raise SpecMismatch(field, f"{label} dtype {value.dtype} is not floating point")
                if not np.isfinite(value).all():
                    raise SpecMismatch(field, f"{label} contains NaN or inf")
        if not isinstance(features.get(TASK), str):
            raise SpecMismatch("instruction", "missing instruction text")


def observation_to_features(obs: Mapping[str, Any], instruction: str | None = None) -> dict[str, Any]:
    """Sim observation (+ instruction) -> one window's features (without actions).

    ``instruction`` overrides ``obs["instruction"]``; one of them must be given.
    """
    text = instruction if instruction is not None else obs.get("instruction")
    if not isinstance(text, str):
        raise SpecMismatch("instruction", "no instruction string given (pass instruction= or obs['instruction'])")
    state = obs.get("state")
    if not isinstance(state, Mapping) or "proprio" not in state:
        raise SpecMismatch("state.proprio", "missing")
    features: dict[str, Any] = {STATE: state["proprio"], TASK: text}
    if "objects" in state:
        features[OBJECTS] = state["objects"]
    for camera, image in (obs.get("cameras") or {}).items():
        features[image_key(camera)] = image
    return features


def collate(windows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Stack a list of windows: arrays gain a leading batch axis, strings become a list."""
    if not windows:
        raise ValueError("cannot collate an empty batch")
    out: dict[str, Any] = {}
    for key in windows[0]:
        values = [w[key] for w in windows]
        out[key] = values if isinstance(values[0], str) else np.stack([np.asarray(v) for v in values])
    return out


class ArrayWindows:
    """In-memory window dataset: each feature an array with a leading window axis, ``task`` a list of str.

    Implements the sampler's fast path ``get_batch(indices)`` (one fancy-index per feature instead of a
    Python loop over windows) and exposes ``sources`` without touching the other features.
    """

    def __init__(self, arrays: Mapping[str, np.ndarray], tasks: Sequence[str]):
        self.arrays = {k: np.asarray(v) for k, v in arrays.items()}
        self.tasks = np.asarray(list(tasks), dtype=object)
        lengths = {k: len(v) for k, v in self.arrays.items()} | {TASK: len(self.tasks)}
        if len(set(lengths.values())) != 1:
            raise ValueError(f"features disagree on the number of windows: {lengths}")
        self._length = len(self.tasks)

    def __len__(self) -> int:
        return self._length

    @property
    def sources(self) -> np.ndarray:
        if SOURCE in self.arrays:
            return self.arrays[SOURCE].astype(np.int64)
        return np.zeros(self._length, dtype=np.int64)

    def __getitem__(self, index: int) -> dict[str, Any]:
        window = {k: v[index] for k, v in self.arrays.items()}
        window[TASK] = str(self.tasks[index])
        return window

    def get_batch(self, indices: np.ndarray) -> dict[str, Any]:
        batch: dict[str, Any] = {k: v[indices] for k, v in self.arrays.items()}
        batch[TASK] = self.tasks[indices].tolist()
        return batch

    @classmethod
    def from_episode(cls, episode: Mapping[str, np.ndarray], task: str, horizon: int, stride: int = 1,
                     source: int = 0) -> ArrayWindows:
        """Windows of one in-memory episode (``observation.*`` ``[T, ...]``, ``action [T, A]``), one every
        ``stride`` steps, as the dataset reader builds them: the chunk ``action[t : t + H]`` padded past the
        episode's end with its last action and flagged in ``action_is_pad``."""
        actions = np.asarray(episode[ACTION], dtype=np.float32)
        starts = np.arange(0, len(actions), stride)
        steps = starts[:, None] + np.arange(horizon)[None, :]
        arrays = {key: np.asarray(value)[starts] for key, value in episode.items() if key.startswith("observation.")}
        arrays[ACTION] = actions[np.minimum(steps, len(actions) - 1)]
        arrays[ACTION_IS_PAD] = steps >= len(actions)
        arrays[SOURCE] = np.full(len(starts), source, dtype=np.int64)
        return cls(arrays, [task] * len(starts))

    @classmethod
    def from_windows(cls, windows: Sequence[Mapping[str, Any]]) -> ArrayWindows:
        """Copy any window dataset (e.g. ``shared.dataset``'s) into memory: one pass instead of one Python
        dict per window per batch. Meant for state windows; camera windows are ~55 KB each."""
        batch = collate([windows[i] for i in range(len(windows))])
        tasks = batch.pop(TASK)
        return cls({k: v for k, v in batch.items() if isinstance(v, np.ndarray)}, tasks)

    @classmethod
    def concatenate(cls, parts: Sequence[ArrayWindows]) -> ArrayWindows:
        """Merge datasets (e.g. D_0 with repair rounds R_k); every part must have the same features."""
        keys = set(parts[0].arrays)
        for part in parts[1:]:
            if set(part.arrays) != keys:
                raise ValueError(f"cannot merge window sets with features {sorted(keys)} and {sorted(part.arrays)}")
        arrays = {k: np.concatenate([p.arrays[k] for p in parts]) for k in keys}
        return cls(arrays, [t for p in parts for t in p.tasks.tolist()])


# Layouts fixed by sim.spec: action [x, y, z, rx, ry, rz, width]; proprio starts [ee_x, ee_y, ee_z, ee_rx,
# ee_ry, ee_rz]. A top-down gripper's yaw is rz, which wraps at +-pi.
_POSITION, _YAW = slice(0, 3), 5


def _wrap(angle):
    return (angle + np.pi) % (2 * np.pi) - np.pi


def to_relative(actions, proprio):
    """Absolute chunks ``[B, H, A]`` -> relative to each window's TCP (``proprio [B, P]``): position minus the
    TCP's, yaw minus its yaw (wrapped to [-pi, pi)); tilt and width stay absolute. numpy or torch."""
    out = actions.clone() if hasattr(actions, "clone") else np.array(actions, copy=True)
    out[..., _POSITION] = actions[..., _POSITION] - proprio[:, None, _POSITION]
    out[..., _YAW] = _wrap(actions[..., _YAW] - proprio[:, None, _YAW])
    return out


def to_absolute(relative, proprio):
    """Inverse of :func:`to_relative` (the yaw wrapped back into [-pi, pi))."""
    out = relative.clone() if hasattr(relative, "clone") else np.array(relative, copy=True)
    out[..., _POSITION] = relative[..., _POSITION] + proprio[:, None, _POSITION]
    out[..., _YAW] = _wrap(relative[..., _YAW] + proprio[:, None, _YAW])
    return out
