"""Model and training configs: plain frozen dataclasses, validated on construction, JSON round-trippable.

Every field carries a comment saying what it is for; ``__post_init__`` refuses a config that could
only fail later (inside a forward pass or while loading a checkpoint), so a bad value is reported where
it was written. Nothing here reads files or the environment: a config is whatever its caller builds.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, Self

OBS_MODES = ("state", "rgb", "rgb+state")
TEXT_ENCODERS = ("minilm", "hashed")
TEXT_NORMS = ("none", "standardize")
ACTION_NORMS = ("mean_std", "min_max")


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ValueError(message)


class JsonConfig:
    """Mixin: ``to_dict``/``from_dict`` for flat dataclasses whose tuple fields arrive as JSON lists.

    ``from_dict`` reads a config written before a field existed with the field's ``LEGACY_DEFAULTS`` value
    (what that code did) rather than today's default: a checkpoint's config must rebuild the model it saved.
    """

    LEGACY_DEFAULTS: ClassVar[dict[str, Any]] = {}

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)  # type: ignore[call-overload]

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Self:
        known = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
        unknown = sorted(set(data) - set(known))
        if unknown:
            raise ValueError(f"{cls.__name__} has no fields {unknown}")
        values = {
            name: tuple(_to_tuple(v) for v in value) if isinstance(value, list) else value
            for name, value in data.items()
        }
        return cls(**{**{k: v for k, v in cls.LEGACY_DEFAULTS.items() if k in known}, **values})


def _to_tuple(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value


@dataclass(frozen=True)
class ModelConfig(JsonConfig):
    """Architecture of the flow-matching action-chunk policy (task policy and skills alike)."""

    # Fields added after checkpoints were first written, with the behaviour those checkpoints were trained with.
    LEGACY_DEFAULTS: ClassVar[dict[str, Any]] = {"relative_actions": False, "supervise_padding": False,
                                                 "yaw_features": False, "text_norm": "none"}

    # Which observation parts feed the encoder: "state" (proprio + object state MLP), "rgb" (a small
    # CNN per camera + proprio) or "rgb+state" (both). The rgb config never sees privileged object state.
    obs_mode: str = "state"
    # Length of the robot proprio vector (observation.state).
    proprio_dim: int = 9
    # Length of the object-state vector (observation.environment_state); used only when obs_mode has "state".
    objects_dim: int = 0
    # Action vector length: [x, y, z, rx, ry, rz, width].
    action_dim: int = 7
    # Chunk length H the model predicts per call.
    horizon: int = 16
    # How many of the H actions a controller executes before asking again (receding horizon).
    n_action_steps: int = 8
    # Camera names (observation.images.<name>) encoded in the rgb modes, in a fixed order.
    cameras: tuple[str, ...] = ("front", "wrist")
    # Expected (height, width) of every camera image.
    image_size: tuple[int, int] = (96, 96)
    # Conv channels of the per-camera CNN, one stride-2 3x3 conv per entry (the first is 5x5).
    cnn_channels: tuple[int, ...] = (16, 32, 64, 64)
    # Spatial-softmax keypoints per camera (robomimic-style); each gives an (x, y) feature pair.
    cnn_keypoints: int = 32
    # Random-shift augmentation in pixels applied to training images (0 disables); DrQ-style.
    image_shift: int = 4
    # Start indices, in the object-state vector, of (x, y, z) world positions (e.g. each cube's centre, the
    # drawer handle); each adds the object's position relative to the gripper's TCP (objects - ee, in units
    # of relative_scale metres) to the state input, so "go to the object" is the same function wherever the
    # object and the gripper are. Empty disables; see relative_position_indices to derive it from names.
    relative_positions: tuple[int, ...] = ()
    relative_scale: float = 0.1
    # Indices of proprio inputs the encoder reads as zero (the relative and yaw features above still come from
    # the raw values). Empty disables. The trainer masks the commanded gripper width of skills by default
    # (services.trainer.jobs.SKILL_MASKED_PROPRIO): a skill that sees half-closed fingers keeps closing them,
    # wherever the cube is; the finger-contact flags still tell it whether it holds something.
    masked_proprio: tuple[int, ...] = ()
    # Indices of object-state inputs the encoder reads as zero (in normalised units: the data's mean), e.g.
    # every cube but its own for a one-object skill (object_inputs derives them from feature names). Give
    # relative_positions only for the objects kept: those features come from the raw values. Empty disables.
    masked_objects: tuple[int, ...] = ()
    # Add sin / cos of the gripper yaw and of twice it (the two-jaw gripper looks the same every half turn) to
    # the state input: the rotation vector's z wraps at +-pi, which a push at yaw pi crosses back and forth.
    # None: the model kind decides (skills yes, task policies no, as for relative_actions).
    yaw_features: bool | None = None
    # Std of Gaussian noise added to the normalised proprio and object-state inputs of training windows
    # (0 disables): the closed-loop policy sees states a little off the demonstrations' and must still act.
    state_noise: float = 0.0
    # Train on the padded steps of a chunk that runs past its episode's end (padded with the last action,
    # i.e. "hold the final command") instead of masking them out. None: the model kind decides (a skill
    # holds -- its demos end when its stage is done, and the shooter keeps running it until the critic is
    # satisfied -- a task policy masks, since its repair segments end where the policy takes over again).
    supervise_padding: bool | None = None
    # Hidden layers (hidden_dim wide) of the observation encoder between its input projection and its
    # cond_dim output; they
    # run once per chunk, not per Euler step, so depth here costs training time but almost no latency.
    encoder_layers: int = 2
    # Width of the observation feature vector that conditions the flow head.
    cond_dim: int = 256
    # Width of each hidden layer of the flow head and the state encoder MLP.
    hidden_dim: int = 256
    # Number of hidden layers of the flow head (3 x 256 is the spike's measured-fast MLP).
    num_layers: int = 3
    # Sinusoidal time-embedding width fed to the flow head.
    time_embed_dim: int = 64
    # Sentence encoder for the instruction: "minilm" (all-MiniLM-L6-v2, shared across tasks) or
    # "hashed" (hashed bag of words; the offline fallback when the sentence model is unavailable).
    text_encoder: str = "minilm"
    # Text embedding width; all-MiniLM-L6-v2 gives 384, the hashed encoder is built to the same width.
    text_dim: int = 384
    # "standardize": centre the embedding on the mean of the strings the model was first trained on and scale
    # their spread to unit RMS per dimension (an affine map kept in the checkpoint, so unseen strings still land
    # among their neighbours). Unit-norm sentence vectors of "pick up the red cube" and "pick up the blue cube"
    # differ by ~0.02 per dimension, which a multi-skill model separates slowly: measured on Stack-3 (3,000 x
    # 256, 40 perturbed starts), pick_blue 0.62 in the four-skill library against 0.95 trained alone.
    # "none": the raw embedding. None: the model kind decides (skills standardise, task policies do not).
    text_norm: str | None = None
    # Euler steps from noise (t = 1) to actions (t = 0) at inference.
    num_inference_steps: int = 10
    # t ~ Beta(alpha, beta) during training (pi0: Beta(1.5, 1), more weight on noisy times).
    time_beta_alpha: float = 1.5
    time_beta_beta: float = 1.0
    # Normalised proprio / object-state inputs are clipped to [-state_clip, state_clip] (0 disables).
    state_clip: float = 5.0
    # How actions are normalised from dataset stats: "mean_std" (z-score) or "min_max" (to [-1, 1]).
    action_norm: str = "mean_std"
    # Predict each chunk relative to the TCP pose it starts from (position minus the TCP's, yaw minus its yaw;
    # UMI's relative trajectories) rather than as absolute world targets. The policy still returns absolute
    # actions. "Descend 5 cm", "lift", "hold still" are then the same numbers anywhere on the table, and the
    # yaw target no longer jumps between -pi and pi. Needs proprio and actions laid out as sim.spec's.
    # Measured (state config, 3,000 x 256, 20 perturbed starts per skill, success held for c x skill_exec more
    # actions): Drawer place_tape 0.25 -> 0.60 (25 demos/stage); Stack-3 skills 0.50 / 0.45 / 0.40 / 0.35 ->
    # 0.65 / 0.65 / 0.75 / 0.35 (100 demos/stage). None: the model kind decides -- skills yes; task policies no
    # (Drawer BC from 50 demos: 0.20-0.25 relative, 0.20-0.50 absolute; Stack-3 0 either way).
    relative_actions: bool | None = None
    # Seed of the generator that draws initial noise when sample() gets noise=None.
    noise_seed: int = 0
    # Clip sampled actions to the per-dimension [min, max] of the training actions: the demos were valid
    # actions, so the clipped chunk is too (the sim refuses out-of-range actions rather than clipping).
    clip_actions: bool = True

    def __post_init__(self) -> None:
        _require(self.obs_mode in OBS_MODES, f"obs_mode must be one of {OBS_MODES}, got {self.obs_mode!r}")
        _require(self.text_encoder in TEXT_ENCODERS, f"text_encoder must be one of {TEXT_ENCODERS}, got {self.text_encoder!r}")
        _require(self.text_norm is None or self.text_norm in TEXT_NORMS,
                 f"text_norm must be one of {TEXT_NORMS}, got {self.text_norm!r}")
        _require(self.action_norm in ACTION_NORMS, f"action_norm must be one of {ACTION_NORMS}, got {self.action_norm!r}")
        for name in ("proprio_dim", "action_dim", "horizon", "cond_dim", "hidden_dim", "num_layers",
                     "time_embed_dim", "text_dim", "num_inference_steps", "cnn_keypoints"):
            _require(getattr(self, name) >= 1, f"{name} must be >= 1, got {getattr(self, name)}")
        _require(all(0 <= i < self.proprio_dim for i in self.masked_proprio),
                 f"masked_proprio indices must lie in [0, {self.proprio_dim}), got {self.masked_proprio}")
        _require(self.encoder_layers >= 0, f"encoder_layers must be >= 0, got {self.encoder_layers}")
        _require(self.objects_dim >= 0, f"objects_dim must be >= 0, got {self.objects_dim}")
        if self.masked_objects:
            _require(self.uses_object_state, "masked_objects needs an obs_mode with object state")
            _require(all(0 <= i < self.objects_dim for i in self.masked_objects),
                     f"masked_objects indices must lie in [0, {self.objects_dim}), got {self.masked_objects}")
        _require(1 <= self.n_action_steps <= self.horizon,
                 f"n_action_steps must be in [1, horizon={self.horizon}], got {self.n_action_steps}")
        _require(self.time_embed_dim % 2 == 0, f"time_embed_dim must be even, got {self.time_embed_dim}")
        _require(self.time_beta_alpha > 0 and self.time_beta_beta > 0, "time Beta parameters must be > 0")
        _require(self.image_shift >= 0, f"image_shift must be >= 0, got {self.image_shift}")
        _require(self.state_noise >= 0, f"state_noise must be >= 0, got {self.state_noise}")
        _require(self.relative_scale > 0, f"relative_scale must be > 0, got {self.relative_scale}")
        if self.relative_positions:
            _require(self.uses_object_state, "relative_positions needs an obs_mode with object state")
            _require(all(0 <= i <= self.objects_dim - 3 for i in self.relative_positions),
                     f"relative_positions {self.relative_positions} must index (x, y, z) triples within "
                     f"objects_dim={self.objects_dim}")
        _require(self.state_clip >= 0, f"state_clip must be >= 0, got {self.state_clip}")
        if self.uses_images:
            _require(len(self.cameras) >= 1, "rgb modes need at least one camera")
            _require(len(set(self.cameras)) == len(self.cameras), f"duplicate camera names in {self.cameras}")
            _require(len(self.image_size) == 2 and min(self.image_size) >= 2 ** len(self.cnn_channels),
                     f"image_size {self.image_size} too small for {len(self.cnn_channels)} stride-2 convs")
            _require(len(self.cnn_channels) >= 1 and min(self.cnn_channels) >= 1, "cnn_channels must be positive")
        if self.uses_object_state:
            _require(self.objects_dim >= 1, f"obs_mode {self.obs_mode!r} needs objects_dim >= 1")

    @property
    def derived_state_dim(self) -> int:
        """Width of the state features computed from proprio and object state (relative positions, yaw)."""
        return 3 * len(self.relative_positions) + (4 if self.yaw_features else 0)

    @property
    def uses_images(self) -> bool:
        return self.obs_mode in ("rgb", "rgb+state")

    @property
    def uses_object_state(self) -> bool:
        return self.obs_mode in ("state", "rgb+state")


def relative_position_indices(objects_names: Sequence[str]) -> tuple[int, ...]:
    """Start index of every ``<name>_x, <name>_y, <name>_z`` run in an object-state layout (a task's
    ``objects_names``): the positions ``ModelConfig.relative_positions`` expresses relative to the gripper."""
    names = list(objects_names)
    return tuple(i for i in range(len(names) - 2)
                 if names[i].endswith("_x") and names[i + 1] == names[i][:-2] + "_y"
                 and names[i + 2] == names[i][:-2] + "_z")


def object_inputs(objects_names: Sequence[str], objects: Sequence[str],
                  relative_positions: Sequence[int]) -> dict[str, tuple[int, ...]]:
    """The ``masked_objects`` and ``relative_positions`` of a model that reads the state of ``objects`` only:
    an object's features are those named ``<object>_<field>`` in ``objects_names`` (a task's layout)."""
    names = list(objects_names)
    unknown = sorted(o for o in objects if not any(n.startswith(f"{o}_") for n in names))
    if unknown:
        raise ValueError(f"no object-state feature of {unknown} in this layout (it has {names})")
    kept = {i for i, name in enumerate(names) if any(name.startswith(f"{o}_") for o in objects)}
    return {"masked_objects": tuple(i for i in range(len(names)) if i not in kept),
            "relative_positions": tuple(i for i in relative_positions if i in kept)}


@dataclass(frozen=True)
class ValueModelConfig(ModelConfig):
    """The value model V(o_t, a_{t:t+H-1}): the policy's observation encoder plus an action-chunk encoder,
    conditioning a flow head over [post-chunk proprio, value]."""

    # The value model scores the absolute chunk it is given; it predicts no actions.
    relative_actions: bool = False
    # Not measured for the value model (its trigger accuracy was tuned without it): off.
    yaw_features: bool = False
    # Width of each per-step action token before the chunk is flattened into the condition.
    action_token_dim: int = 32
    # Flow samples averaged into one value estimate (the paper's detector uses a few).
    value_samples: int = 8
    # Trigger threshold tau: shoot a skill when V < tau (the paper's midpoint 0 between targets +-0.5).
    value_threshold: float = 0.0
    # Value targets (+-0.5) are multiplied by this before flow matching so they sit at unit scale,
    # like the normalised state coordinates they are predicted jointly with.
    value_scale: float = 2.0

    def __post_init__(self) -> None:
        super().__post_init__()
        _require(self.action_token_dim >= 1, f"action_token_dim must be >= 1, got {self.action_token_dim}")
        _require(self.value_samples >= 1, f"value_samples must be >= 1, got {self.value_samples}")
        _require(self.value_scale > 0, f"value_scale must be > 0, got {self.value_scale}")
        _require(not self.relative_actions, "the value model reads absolute chunks: relative_actions must be False")


@dataclass(frozen=True)
class TrainConfig(JsonConfig):
    """How one training run goes; the same for policy, skill and value models."""

    # Optimiser steps to take.
    steps: int = 3000
    # Windows per step.
    batch_size: int = 256
    # Peak AdamW learning rate. Measured on 50 Stack-3 / Drawer demos (state config, 3000 x 256): 3e-3
    # reached a 0.6x lower loss than 3e-4 and halved the open-loop action error.
    lr: float = 3e-3
    # AdamW decoupled weight decay.
    weight_decay: float = 1e-4
    # Linear warm-up steps before the peak learning rate.
    warmup_steps: int = 100
    # "cosine" decays to lr * min_lr_ratio over the run; "constant" keeps the peak after warm-up.
    lr_schedule: str = "cosine"
    min_lr_ratio: float = 0.1
    # Global gradient-norm clip (0 disables).
    grad_clip: float = 1.0
    # Exponential moving average of the weights saved as the checkpoint (0 disables; e.g. 0.999).
    ema_decay: float = 0.0
    # Seed of window sampling, flow noise and times, and weight init: same seed, same data -> same weights.
    seed: int = 0
    # torch intra-op threads during training (this CPU is shared: keep it small).
    num_threads: int = 2
    # Where to train ("cpu", "cuda", "cuda:1"); checkpoints are always written from CPU copies.
    device: str = "cpu"
    # Log the mean loss every this many steps into the returned loss history.
    log_every: int = 50
    # Show a tqdm progress bar with the running loss.
    progress: bool = True
    # Copy a dataset without a get_batch fast path into memory before training when its windows hold no
    # camera images (state windows are small; fetching 256 windows one by one costs as much as a step).
    materialize_state_windows: bool = True
    # Sampling weight of a window at an episode's last frame (its chunk all padding after the first step: the
    # final command held) for models that train on padding (skills): a skill demo holds its finished state for
    # one window, the shooter keeps the skill running for c x skill_exec more actions; a place skill then came
    # back down and knocked its cube off. Measured on Stack-3 (60 perturbed starts, held): places 0.60 / 0.67
    # -> 0.82 / 0.88. In-memory (state) windows only.
    end_weight: float = 8.0
    # Per-source sampling weights (Sirius-style), as (source id, weight) pairs; sources not listed keep 1.0.
    # They multiply the dataset's own per-window weights (a merge's shares), uniform if it has none.
    source_weights: tuple[tuple[int, float], ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        for name in ("steps", "batch_size", "num_threads", "log_every"):
            _require(getattr(self, name) >= 1, f"{name} must be >= 1, got {getattr(self, name)}")
        _require(self.lr > 0, f"lr must be > 0, got {self.lr}")
        _require(self.weight_decay >= 0, f"weight_decay must be >= 0, got {self.weight_decay}")
        _require(self.warmup_steps >= 0, f"warmup_steps must be >= 0, got {self.warmup_steps}")
        _require(self.lr_schedule in ("cosine", "constant"), f"lr_schedule must be cosine|constant, got {self.lr_schedule!r}")
        _require(0.0 <= self.min_lr_ratio <= 1.0, f"min_lr_ratio must be in [0, 1], got {self.min_lr_ratio}")
        _require(self.grad_clip >= 0, f"grad_clip must be >= 0, got {self.grad_clip}")
        _require(0.0 <= self.ema_decay < 1.0, f"ema_decay must be in [0, 1), got {self.ema_decay}")
        _require(self.end_weight > 0, f"end_weight must be > 0, got {self.end_weight}")
        for source, weight in self.source_weights:
            _require(weight >= 0, f"source {source} has negative weight {weight}")
