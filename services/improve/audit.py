"""The paper's Table 2 against sim ground truth: value triggers, judge decisions, skill repairs.

* Trigger accuracy: the frozen value model on held-out labelled episodes (chunk-level accuracy,
  precision, recall; failures caught within a horizon before they happen).
* From a round's events, where the shooter recorded the truth beside each judge decision:
  judge stage/skill accuracy (select), skill repair success (was the stage truly repaired when
  the judge was asked), judge verify accuracy, judge completion accuracy.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from shared.messages import EpisodeEvent


def _ratio(hits: int, total: int) -> float | None:
    return round(hits / total, 4) if total else None


def trigger_audit(value_path: str, labelled: Path, held_out_from: int, stride: int) -> dict[str, Any]:
    """The value model scored every ``stride`` steps of the held-out episodes (the shooter scores a chunk
    every n_exec actions)."""
    from services.learning import load_checkpoint, score_episode, trigger_report
    from services.trainer.data import failure_steps
    from shared.dataset import DatasetReader

    model = load_checkpoint(value_path, kind="value")
    reader = DatasetReader(labelled)
    images = model.config.obs_mode != "state"
    scored = []
    for position in range(held_out_from, reader.num_episodes):
        episode = reader.episodes[position]
        data = reader.load_episode(position, images=images)
        arrays = {k: v for k, v in data.items() if k.startswith("observation.") or k == "action"}
        scored.append(score_episode(model, arrays, episode["task"], failure_steps(episode), stride=stride))
    if not scored:
        return {"held_out_episodes": 0}
    report = trigger_report(scored, horizon=model.config.horizon).to_dict()
    return {"held_out_episodes": len(scored), **{k: (None if v != v else v) for k, v in report.items()}}


def rollout_audit(events: Sequence[EpisodeEvent]) -> dict[str, Any]:
    select = [e.data for e in events if e.kind == "select" and "truth" in e.data]
    verify = [e.data for e in events if e.kind == "verify" and "truth" in e.data]
    complete = [e.data for e in events if e.kind == "complete" and "truth" in e.data]
    chosen = [d for d in select if d.get("needed")]
    repaired = [bool(d["truth"]["predicates"][d["stage"]]) for d in verify]
    return {
        "triggers": sum(e.kind == "trigger" for e in events),
        "selections": len(select),
        "judge_stage_accuracy": _ratio(sum(d["stage"] == d["truth"]["stage_index"] for d in chosen), len(chosen)),
        "trials": len(verify),
        "skill_repair_success": _ratio(sum(repaired), len(repaired)),
        "judge_verify_accuracy": _ratio(sum(bool(d["accepted"]) == r for d, r in zip(verify, repaired, strict=True)),
                                        len(verify)),
        "accepted": sum(bool(d["accepted"]) for d in verify),
        "completion_checks": len(complete),
        "judge_completion_accuracy": _ratio(sum(bool(d["complete"]) == bool(d["truth"]["success"])
                                                for d in complete), len(complete)),
        "discards": sum(e.kind == "discard" for e in events),
        "infrastructure_failures": sum(e.kind == "infrastructure_failure" for e in events),
    }
