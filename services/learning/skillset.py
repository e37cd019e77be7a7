"""A skill library of one model per skill: the same interface as the one multi-skill :class:`SkillModel`.

Why separate models (the default of ``skillshot improve``): measured on Stack-3, from 40 perturbed starts
each, on the same demonstrations (4 x 1,500 steps against 1 x 3,000 of batch 256), the weak skill of one
model conditioned on four descriptions, ``pick_blue``, rose from 0.50 to 0.72 as a model of its own
(``services/learning/README.md``). A member has no other skill's actions to mix in where the states of two
skills look alike, and its TCP-relative actions are normalised over its own demonstrations only (a pick's
small moves are not squeezed into the range of a place's long carry). Training costs the same per step, so
the library's time is members x steps; serving runs one forward pass per member a batch names.

What sharing keeps: members are keyed by skill name, and a member trains on every demonstration whose
instruction is its description, from any dataset of the mix. Two tasks that both name "pick up the red
cube" train one member on the union of their demonstrations (paper §3.3). What it gives up is transfer
between *different* descriptions through nearby text embeddings ("pick up the cube" shaping "pick up the
sponge"); the shared :class:`SkillModel` keeps that, and ``--per-skill false`` trains one.

On disk a skill set is one checkpoint directory (written atomically, like every checkpoint) whose
``meta.json`` has ``"layout": "skill_set"`` and names one ordinary single-skill checkpoint per member,
each in a subdirectory: ``services.learning.checkpoint`` saves and loads both layouts.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from services.learning.features import ObservationSpec
from services.learning.policy import ChunkPolicy, InstructedPolicy, Observation, SkillModel


class SkillSet(ChunkPolicy):
    """Skill name -> its own :class:`SkillModel` (holding just that skill); a ``sample_batch`` request goes
    to the member whose description is the observation's instruction."""

    kind = "skill"

    def __init__(self, members: Mapping[str, SkillModel]):
        if not members:
            raise ValueError("a skill set needs at least one member")
        for name, member in members.items():
            if set(member.skills) != {name}:
                raise ValueError(f"member {name!r} must hold exactly that skill, it holds {sorted(member.skills)}")
        specs = {name: member.spec.to_dict() for name, member in members.items()}
        first = next(iter(specs.values()))
        odd = sorted(name for name, spec in specs.items() if spec != first)
        if odd:
            raise ValueError(f"members {odd} read other observations than {next(iter(specs))!r}")
        self.members = dict(members)
        self._by_description = {member.skills[name]: member for name, member in self.members.items()}
        if len(self._by_description) != len(self.members):
            raise ValueError("two members of a skill set have the same description")
        self.checkpoint_id: str | None = None
        self.parent_checkpoint_id: str | None = None
        self.checkpoint_meta: dict[str, Any] | None = None

    @property
    def skills(self) -> dict[str, str]:
        return {name: member.skills[name] for name, member in self.members.items()}

    @property
    def config(self):
        """The members' model config (they share its shape; their weights and normalisation differ)."""
        return next(iter(self.members.values())).config

    @property
    def spec(self) -> ObservationSpec:
        return next(iter(self.members.values())).spec

    def eval(self) -> SkillSet:
        for member in self.members.values():
            member.eval()
        return self

    def for_skill(self, name: str) -> InstructedPolicy:
        """The named skill as a stand-alone :class:`ChunkPolicy` (its own member, its description fixed)."""
        if name not in self.members:
            raise KeyError(f"unknown skill {name!r}; this library has {sorted(self.members)}")
        return self.members[name].for_skill(name)

    def sample_batch(self, observations: Sequence[Observation], noise: np.ndarray | None = None) -> np.ndarray:
        """One forward pass per member that the batch's instructions name; an instruction that is no member's
        description raises ``KeyError`` naming it."""
        if noise is not None and (np.ndim(noise) != 3 or len(noise) != len(observations)):
            raise ValueError(f"noise must be [batch={len(observations)}, horizon, action_dim], got {np.shape(noise)}")
        groups: dict[str, list[int]] = {}
        for i, obs in enumerate(observations):
            description = obs.get("instruction")
            if description not in self._by_description:
                raise KeyError(f"no skill of this library is described as {description!r}; "
                               f"known: {sorted(self._by_description)}")
            groups.setdefault(description, []).append(i)
        out: list[np.ndarray | None] = [None] * len(observations)
        for description, indices in groups.items():
            part_noise = None if noise is None else np.asarray(noise)[indices]
            chunks = self._by_description[description].sample_batch([observations[i] for i in indices], part_noise)
            for i, chunk in zip(indices, chunks, strict=True):
                out[i] = chunk
        return np.stack(out)
