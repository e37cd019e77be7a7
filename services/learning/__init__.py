"""Learned components of skillshot: flow-matching task policy and skill library, value model, checkpoints,
and the training loop. A library, not a service: the servers and the trainer service wrap it.

Typical use::

    from services.learning import ModelConfig, TrainConfig, train, load_checkpoint
    result = train(windows, TrainConfig(steps=3000), "checkpoints", kind="policy",
                   model_config=ModelConfig(obs_mode="state", proprio_dim=9, objects_dim=14), stats=stats)
    policy = load_checkpoint(result.checkpoint_path, kind="policy")
    chunk = policy.sample({**obs, "instruction": "stack the cubes"}, noise=None)   # float32 [16, 7]
"""

import os

# Before torch loads its OpenMP runtime: threads that sleep instead of spinning while they wait. Measured on
# the 2-core machine (600 training steps, 2 threads): 12.6 s alone either way; beside a busy process 25.2 s
# spinning vs 15.9 s passive; two trainings at once 255 s each spinning vs 16.7 s passive. A user's own
# setting wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from services.learning.checkpoint import CheckpointError, CheckpointInfo, load_checkpoint, save_checkpoint
from services.learning.config import ModelConfig, TrainConfig, ValueModelConfig
from services.learning.features import ArrayWindows, ObservationSpec, SpecMismatch, observation_to_features
from services.learning.policy import ChunkPolicy, FlowPolicy, InstructedPolicy, SkillLibrary, SkillModel
from services.learning.skillset import SkillSet
from services.learning.train import TrainResult, WindowSampler, train
from services.learning.value import ChunkCritic, ValueEstimate, ValueModel
from services.learning.value_labels import (
    ScoredEpisode,
    TriggerReport,
    score_episode,
    trigger_report,
    value_targets,
    value_windows,
)

__all__ = [
    "ArrayWindows", "CheckpointError", "CheckpointInfo", "ChunkCritic", "ChunkPolicy", "FlowPolicy", "InstructedPolicy",
    "ModelConfig", "ObservationSpec", "ScoredEpisode", "SkillLibrary", "SkillModel", "SkillSet", "SpecMismatch", "TrainConfig",
    "TrainResult", "TriggerReport", "ValueEstimate", "ValueModel", "ValueModelConfig", "WindowSampler",
    "load_checkpoint", "observation_to_features", "save_checkpoint", "score_episode", "train",
    "trigger_report", "value_targets", "value_windows",
]
