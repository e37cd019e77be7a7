"""The report of an experiment: results.json, report.md and PNG plots, from the run's state."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from services.shooter.loop import TIMED_COMPONENTS, total_timings
from services.shooter.metrics import plateau


def format_rate(value: float | None) -> str:
    """A rate or accuracy for a table: two decimals, "-" where there was nothing to measure."""
    return "-" if value is None else f"{value:.2f}"


def of_episodes(rate: float | None, episodes: int | None) -> str:
    """A per-episode rate with the count it comes from ("0.33 (3 of 9)"): on a few held-out episodes
    1.00 may be one episode of one."""
    if rate is None or math.isnan(rate):
        return format_rate(None)
    if episodes is None:  # a results.json written before the counts were kept
        return format_rate(rate)
    return f"{format_rate(rate)} ({round(rate * episodes)} of {episodes})"


def _verify_rule(config: dict[str, Any]) -> str:
    """When the judge verifies a skill trial, if not only by the paper's rule (a run recorded before the
    setting existed ran by that rule)."""
    every = config.get("verify_every", 0)
    return f", also asked to verify every {every} skill actions of a trial" if every else ""


def retained_counts(rollouts: list[dict[str, Any]]) -> tuple[int, int]:
    """(segments, frames) kept as R_k: accepted repairs of rollouts the judge confirmed complete."""
    segments = [s for r in rollouts if r["status"] == "complete" for s in r["segments"] if s["accepted"]]
    return len(segments), sum(s["end"] - s["start"] for s in segments)


def rows(state: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per evaluated checkpoint: the initial policy, then each round's update."""
    out = [{"round": "initial", "eval": state["phases"]["eval0"], "checkpoint": state["phases"]["policy0"]}]
    for record in state["rounds"]:
        rollouts = record["collect"]["rollouts"]
        statuses = {s: sum(r["status"] == s for r in rollouts) for s in
                    ("complete", "incomplete", "discarded", "failed-infrastructure")}
        segments, frames = retained_counts(rollouts)
        out.append({"round": record["round"], "eval": record["eval"], "checkpoint": record["update"],
                    "statuses": statuses, "retained_segments": segments, "retained_frames": frames,
                    "collect_s": record["collect"]["wall_s"], "update_s": record["update"].get("wall_s"),
                    "eval_s": record["eval"].get("wall_s"), "control_hz": record["collect"].get("control_hz"),
                    "steps": sum(r["steps"] for r in rollouts), "timings_s": total_timings(rollouts),
                    "robots": record["collect"].get("robots", 1),
                    "audit": record["audit"]})
    return out


def _ci(estimate: dict[str, Any]) -> str:
    low, high = estimate["ci95"]
    return f"{estimate['mean']:.2f} [{low:.2f}, {high:.2f}]"


def _timing_table(rounds: list[dict[str, Any]]) -> list[str]:
    """Where the shooting rollouts' wall time went, per executed action of one robot (the critic's checks
    of skill chunks run while the robot executes them, so the parts may add up to more than the total)."""
    lines = ["", "## Where the shooting rollouts' time goes (ms per executed action)", "",
             "| round | " + " | ".join(TIMED_COMPONENTS) + " | total |", "|---" * (len(TIMED_COMPONENTS) + 2) + "|"]
    for r in rounds:
        if not r["steps"]:
            continue
        cells = [f"{1e3 * r['timings_s'][c] / r['steps']:.2f}" for c in TIMED_COMPONENTS]
        # one robot's wall time per action: its closed-loop rate (robots collect side by side)
        total = 1e3 / r["control_hz"] if r.get("control_hz") else 1e3 * r["collect_s"] / r["steps"]
        lines.append(f"| {r['round']} | " + " | ".join(cells) + f" | {total:.2f} |")
    return lines


def write(state: dict[str, Any], config: dict[str, Any], out: Path) -> dict[str, Any]:
    table = rows(state)
    success = [r["eval"]["success"]["mean"] for r in table]
    progress = [r["eval"]["progress"]["mean"] for r in table]
    results = {"config": config, "rounds": table, "plateau": {"success": plateau(success),
                                                              "progress": plateau(progress)},
               "initial_success": success[0], "final_success": success[-1],
               "value_trigger_audit": state["phases"]["value"].get("trigger_audit"),
               "phase_wall_s": {k: v.get("wall_s") for k, v in state["phases"].items() if isinstance(v, dict)}}
    (out / "results.json").write_text(json.dumps(results, indent=2))
    _plot(table, out / "unaided.png", config)
    (out / "report.md").write_text(_markdown(results, config))
    return results


def _plot(table: list[dict[str, Any]], path: Path, config: dict[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = list(range(len(table)))
    fig, ax = plt.subplots(figsize=(6, 3.6), dpi=120)
    for metric, colour in (("success", "tab:blue"), ("progress", "tab:orange")):
        mean = [r["eval"][metric]["mean"] for r in table]
        low = [r["eval"][metric]["ci95"][0] for r in table]
        high = [r["eval"][metric]["ci95"][1] for r in table]
        ax.plot(x, mean, marker="o", color=colour, label=f"unaided {metric}")
        ax.fill_between(x, low, high, color=colour, alpha=0.2)
    ax.set_xticks(x, ["init"] + [str(r["round"]) for r in table[1:]])
    ax.set_xlabel("update round")
    ax.set_ylim(-0.02, 1.02)
    n = table[0]["eval"]["success"]["n"]
    ax.set_title(f"{config['task']} ({config['obs_mode']} config): task policy alone, N={n}, 95% CI")
    ax.legend(loc="upper left")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _robots(table: list[dict[str, Any]]) -> str:
    """How many robots collected and evaluated the rounds, when more than one (a run may change its number
    on a resume)."""
    counts = [r.get("robots", 1) for r in table[1:]]
    if not counts or set(counts) == {1}:
        return ""
    if len(set(counts)) == 1:
        return f" on {counts[0]} robots side by side (control rates are per robot)"
    listed = ", ".join(f"round {r['round']}: {n}" for r, n in zip(table[1:], counts, strict=True))
    return f" on several robots side by side ({listed}; control rates are per robot)"


def _markdown(results: dict[str, Any], config: dict[str, Any]) -> str:
    table = results["rounds"]
    n = table[0]["eval"]["success"]["n"]
    lines = [
        f"# skillshot improve: {config['task']}",
        "",
        f"Observation config `{config['obs_mode']}`"
        + (" (object poses as policy input: a robomimic-style stand-in for perception)."
           if config["obs_mode"] == "state" else "."),
        f"{config['n_demos']} expert demos in D_0, {config['rollouts']} shooting rollouts per round"
        f"{_robots(table)}, "
        f"judge `{config['judge']}`{_verify_rule(config)}. Unaided evaluation: the task policy alone on {n} fixed "
        "seeds disjoint from demonstration and collection seeds; 95 % bootstrap confidence intervals.",
        "",
        "| round | unaided success | temporal progress | rollouts (complete / incomplete / discarded / infra) "
        "| repairs retained (segments, frames) | collect / update / eval s |",
        "|---|---|---|---|---|---|",
    ]
    for r in table:
        if r["round"] == "initial":
            lines.append(f"| initial | {_ci(r['eval']['success'])} | {_ci(r['eval']['progress'])} | - | - | - |")
            continue
        s = r["statuses"]
        lines.append(
            f"| {r['round']} | {_ci(r['eval']['success'])} | {_ci(r['eval']['progress'])} | "
            f"{s['complete']} / {s['incomplete']} / {s['discarded']} / {s['failed-infrastructure']} | "
            f"{r['retained_segments']}, {r['retained_frames']} | "
            f"{r['collect_s']:.0f} / {r['update_s'] or 0:.0f} / {r['eval_s'] or 0:.0f} |")
    lines += ["", f"Plateau (best of the last three evaluations): success {results['plateau']['success']:.2f}, "
              f"progress {results['plateau']['progress']:.2f}.", "", "![unaided](unaided.png)", "",
              "## Audit against sim ground truth", "",
              "| round | triggers | judge stage accuracy | trials | skill repair success | judge verify accuracy "
              "| judge completion accuracy | control rate (Hz) |", "|---|---|---|---|---|---|---|---|"]
    for r in table[1:]:
        a = r["audit"]
        lines.append(f"| {r['round']} | {a['triggers']} | {format_rate(a['judge_stage_accuracy'])} | {a['trials']} | "
                     f"{format_rate(a['skill_repair_success'])} | {format_rate(a['judge_verify_accuracy'])} | "
                     f"{format_rate(a['judge_completion_accuracy'])} | {r['control_hz']} |")
    trig = results.get("value_trigger_audit") or {}
    if trig.get("held_out_episodes"):
        lines += ["", f"Value-model triggers on {trig['held_out_episodes']} held-out labelled episodes: "
                  f"accuracy {format_rate(trig['accuracy'])}, precision {format_rate(trig['precision'])}, recall {format_rate(trig['recall'])}, "
                  f"failure episodes caught within a horizon before the failure "
                  f"{of_episodes(trig['failures_caught'], trig.get('failure_episodes'))}, "
                  f"failure-free episodes with a false alarm "
                  f"{of_episodes(trig['false_alarm_episodes'], trig.get('success_episodes'))}."]
    lines += _timing_table(table[1:])
    lines += ["", "## Wall-clock per phase (s)", "", "| phase | s |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in results["phase_wall_s"].items() if v is not None]
    return "\n".join(lines) + "\n"
