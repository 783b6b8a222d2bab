"""``navstudy inspect FILE.mcap``: what a trial log holds, in a few lines (or as JSON).

Who and what (pseudonym, scenario, condition, seed, attempt, operator, software version, wall-clock
start), how long it ran, whether the file is complete or salvaged (and the salvage notes), its channels
with their schemas and message counts, and the trial's metrics: the logged ``/trial/outcome`` when
present, else what :func:`experiment.replay.verify.trial_metrics` can recompute from the messages.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any

from experiment.live import format_timing, timing_summary
from experiment.log import format as lf
from experiment.log.reader import TrialLog
from experiment.replay.verify import (
    METRIC_ROWS,
    SHAPE_ERRORS,
    format_metric,
    load_trial,
    malformed,
    status_line,
    trial_metrics,
)

__all__ = ["format_inspection", "inspect_trial"]

_WHO = ("pseudonym", "scenario", "condition", "seed", "attempt", "operator", "software_version", "wall_clock_start",
        "time_limit_s", "counterfactual_of", "format_version")


def _jsonable(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    return v


def inspect_trial(source: Path | str | TrialLog) -> dict:
    """A JSON-ready summary of one trial log (see the module docstring)."""
    log = source if isinstance(source, TrialLog) else load_trial(source)
    md = log.metadata
    notes = list(log.notes)
    sha = md.get("protocol_sha256", "")
    if sha and hashlib.sha256(md.get("protocol_toml", "").encode("utf-8")).hexdigest() != sha:
        notes.insert(0, f"the logged protocol_toml does not match the logged protocol_sha256: the {lf.METADATA_NAME} "
                        "record (which has no CRC) is damaged")
    try:
        metrics, where = trial_metrics(log)
    except SHAPE_ERRORS as exc:  # a log whose messages do not have their schemas' shape: say so, go on
        metrics, where = {}, "not available"
        notes.append(str(malformed(log, exc, "its metrics cannot be computed")))
    channels = {}
    topics = [t for t in lf.CHANNELS if t in log.messages] + sorted(set(log.messages) - set(lf.CHANNELS))
    for t in topics:
        channels[t] = {"schema": log.schemas.get(t, ""), "messages": len(log.messages[t])}
    last = log.last_log_time_ns
    out = {
        "file": str(log.path),
        **{k: md.get(k, "") for k in _WHO},
        "protocol_sha256": md.get("protocol_sha256", ""),
        "duration_s": (last / 1e9) if last is not None else 0.0,
        "status": "complete" if log.complete else ("salvaged" if log.salvaged else "incomplete"),
        "status_detail": status_line(log),
        "complete": log.complete,
        "salvaged": log.salvaged,
        "lost_bytes": log.lost_bytes,
        "messages": log.message_count,
        "channels": channels,
        "metrics": metrics,
        "metrics_from": where,
        "live_timing": timing_summary(log.payloads(lf.TOPIC_LIVE_TIMING)),
        "notes": notes,
    }
    return _jsonable(out)


def format_inspection(info: dict) -> str:
    """The human-readable form of :func:`inspect_trial`'s summary."""
    lines = [f"{info['file']}"]
    who = [("participant", info["pseudonym"]), ("scenario", info["scenario"]), ("condition", info["condition"]),
           ("seed", info["seed"]), ("attempt", info["attempt"]), ("operator", info["operator"]),
           ("software", f"navstudy {info['software_version']} (log format {info['format_version']})"),
           ("started", info["wall_clock_start"] + " (wall clock)"),
           ("duration", f"{info['duration_s']:.2f} s of simulated time (limit {info['time_limit_s']} s)"),
           ("file status", info["status_detail"])]
    if info.get("counterfactual_of"):
        who.append(("counterfactual of", f"the file with SHA-256 {info['counterfactual_of']} (open-loop re-use of "
                                         "its operator input: not a real trial)"))
    w = max(len(k) for k, _ in who)
    lines.extend(f"  {k:<{w}}  {v}" for k, v in who)
    lines.append("")
    lines.append(f"  channels ({info['messages']} messages)")
    tw = max((len(t) for t in info["channels"]), default=0)
    sw = max((len(c["schema"]) for c in info["channels"].values()), default=0)
    for t, c in info["channels"].items():
        lines.append(f"    {t:<{tw}}  {c['schema']:<{sw}}  {c['messages']:>7}")
    lines.append("")
    lines.append(f"  metrics, {info['metrics_from']}")
    m = info["metrics"]
    rows = [(label, format_metric(k, m[k])) for k, label, _ in METRIC_ROWS if k in m]
    if "completed" in m:
        rows.insert(0, ("completed", "—" if m["completed"] is None else ("yes" if m["completed"] else "no")))
    known = {k for k, _, _ in METRIC_ROWS} | {"completed", "scenario", "condition", "time_limit_s"}
    rows.extend((k, format_metric(k, v)) for k, v in m.items() if k not in known)
    lw = max((len(r[0]) for r in rows), default=0)
    lines.extend(f"    {label:<{lw}}  {v}" for label, v in rows)
    if info.get("live_timing"):
        lines.append("")
        lines.append("  live timing (/live/timing)")
        lines.extend(f"    {line}" for line in format_timing(info["live_timing"]))
    if info["notes"]:
        lines.append("")
        lines.append("  notes")
        lines.extend(f"    - {n}" for n in info["notes"])
    return "\n".join(lines)


def inspect_json(info: dict) -> str:
    return json.dumps(info, indent=2, ensure_ascii=False)
