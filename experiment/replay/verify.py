"""Replaying logged trials: load a log (checked), verify it re-simulates exactly, re-run its input counterfactually.

A trial is a pure function of (protocol, condition, seed, operator input stream), and its log carries all
four: the protocol's full TOML text, the condition and the seed in the ``navstudy.trial`` metadata, and
the operator's command at every control step on ``/operator/command`` (u_h and the "ended" flag). So:

* :func:`verify` re-runs the trial from the logged protocol, condition, seed and input stream
  (:class:`experiment.devices.ReplayDevice`) into a temporary file and compares every logged message with
  the re-simulation, topic by topic and in order, payloads as decoded JSON with exact float equality
  (``-0.0`` and ``0.0`` differ; ``1`` and ``1.0`` differ). The trial metadata (wall clock) is not
  compared. A log made by another build (its ``software_version`` is not :func:`experiment.build_id`) is
  named in a note: a difference may then come from a change of the software, not from damage. A salvaged
  (truncated) log is compared as far as it goes: the re-simulation is fed the salvaged input stream and
  each topic's salvaged messages must be the start of the re-simulated ones.
* :func:`counterfactual` feeds the logged input stream, open loop, to the controller under another
  condition (same protocol, same seed, so the same plant and sensor noise draws) and writes a new trial
  file marked as counterfactual (metadata ``counterfactual_of`` = SHA-256 of the source file, operator
  ``replay:<source file name>``). What this does *not* mean: the logged input was produced by a person
  (or a simulated operator) reacting to what they saw under the *original* condition: its arrow, its
  force, its path. Under the other condition they would have seen other things and moved differently.
  The counterfactual shows how the controller alone responds to the same hand motion; it is not a
  prediction of that participant's performance under the other condition. When the logged stream ends
  before the counterfactual trial does (the source completed early, ended by the operator, or was
  truncated), u_h = 0 is held for the rest, and the result says for how long.
* :func:`trial_metrics` gives a trial's metrics: the logged ``/trial/outcome`` when present, else what can
  be recomputed from the messages (a salvaged log).

Errors a person can act on (no such file, not an MCAP file, an MCAP file without navstudy metadata, an
unusable logged protocol, an output that exists) raise :class:`TrialFileError`, a
:class:`experiment.errors.UserError`: ``navstudy`` prints it as one line and exits with status 2.
"""

from __future__ import annotations

import hashlib
import math
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from experiment import build_id
from experiment.control.conditions import CONDITIONS, get_condition
from experiment.devices import InputExhaustedError, ReplayDevice
from experiment.errors import UserError
from experiment.log import format as lf
from experiment.log.format import partial_path
from experiment.log.metrics import COUNT_METRICS, METRIC_TOPICS, compute_metrics, diagnostic_metrics, log_data
from experiment.log.reader import CorruptLogError, TrialLog, read_trial
from experiment.operators.model import Command, Observation
from experiment.protocol import Protocol, ProtocolError, parse_protocol
from experiment.trial import TrialInfo, TrialResult, run_trial

__all__ = [
    "CounterfactualResult",
    "Difference",
    "HeldReplayDevice",
    "TrialFileError",
    "VerifyResult",
    "compare_logs",
    "counterfactual",
    "file_sha256",
    "load_trial",
    "logged_inputs",
    "logged_protocol",
    "trial_metrics",
    "verify",
]

REQUIRED_METADATA = ("scenario", "condition", "seed", "protocol_toml")
"""Metadata keys without which a file is not usable as a navstudy trial log."""

ABORT_PREFIX = "trial aborted:"


class TrialFileError(UserError):
    """A trial file that cannot be used as asked (missing, not MCAP, not navstudy, output exists ...)."""


# --------------------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------------------


def load_trial(path: Path | str) -> TrialLog:
    """Read a navstudy trial log (salvaging a truncated one); a person's mistake raises TrialFileError."""
    path = Path(path)
    if path.is_dir():
        raise TrialFileError(f"{path} is a directory, not a trial log (.mcap file)")
    try:
        log = read_trial(path)
    except FileNotFoundError as e:
        raise TrialFileError(e.strerror or f"no trial log {path}") from None
    except CorruptLogError as e:
        raise TrialFileError(str(e)) from None
    except OSError as e:
        raise TrialFileError(f"{path}: cannot read it ({e.strerror or e})") from None
    if not log.metadata and log.salvaged and not log.damaged:
        raise TrialFileError(
            f"{path}: cut off after {path.stat().st_size} bytes, before its {lf.METADATA_NAME!r} record was "
            "complete (a writer killed at once, or a truncated copy): nothing to replay"
        )
    if not log.metadata:
        raise TrialFileError(
            f"{path}: an MCAP file without navstudy trial metadata (no {lf.METADATA_NAME!r} record): "
            "not a navstudy trial log"
        )
    missing = [k for k in REQUIRED_METADATA if not log.metadata.get(k)]
    if missing:
        raise TrialFileError(f"{path}: the {lf.METADATA_NAME} metadata lacks {', '.join(missing)}: cannot replay it")
    return log


def _as_log(source: Path | str | TrialLog) -> TrialLog:
    return source if isinstance(source, TrialLog) else load_trial(source)


def logged_protocol(log: TrialLog) -> Protocol:
    """The protocol the trial ran under, parsed back from the logged TOML text."""
    try:
        return parse_protocol(log.metadata["protocol_toml"], f"{log.path} (logged protocol_toml)")
    except ProtocolError as e:
        raise TrialFileError(f"the logged protocol cannot be used: {e}") from None


MAX_COMMAND_RATE = 1000.0
"""m/s: a logged u_h beyond this is no operator's command (a protocol caps any rate of the path at
100 m/s, the devices map the handle to well under 10 m/s); replaying it would only overflow."""


def _command_problem(payload: Any) -> str | None:
    """What makes a logged ``/operator/command`` payload unusable as replay input (None: nothing)."""
    if not isinstance(payload, dict):
        return f"the message is a {type(payload).__name__}, not an object"
    u_h, ended = payload.get("u_h", _MISSING), payload.get("ended", _MISSING)
    if u_h is _MISSING or ended is _MISSING:
        return f"it has no {'u_h' if u_h is _MISSING else 'ended'} field"
    numbers = isinstance(u_h, list) and len(u_h) == 2 and all(
        isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in u_h)
    if not numbers:
        return f"u_h must be two finite numbers, got {_show(u_h)}"
    if max(abs(v) for v in u_h) > MAX_COMMAND_RATE:
        return f"u_h {_show(u_h)} is beyond any operator's command (at most {MAX_COMMAND_RATE:g} m/s)"
    if not isinstance(ended, bool):
        return f"ended must be true or false, got {_show(ended)}"
    return None


def logged_inputs(log: TrialLog) -> tuple[list[list[float]], list[bool], str]:
    """(u_h per step, ended per step, device name) from ``/operator/command``; a command that cannot be
    replayed (not two finite numbers, beyond :data:`MAX_COMMAND_RATE`, no ``ended`` flag) raises
    :class:`TrialFileError` naming the file, the message and what was expected."""
    for i, (t, payload) in enumerate(log.messages.get(lf.TOPIC_OPERATOR_COMMAND, [])):
        problem = _command_problem(payload)
        if problem is not None:
            raise TrialFileError(f"{log.path}: {lf.TOPIC_OPERATOR_COMMAND} message #{i} at t = {t / 1e9:.3f} s "
                                 f"cannot be replayed: {problem}")
    cmds = log.payloads(lf.TOPIC_OPERATOR_COMMAND)
    u_h = [list(c["u_h"]) for c in cmds]
    ended = [bool(c["ended"]) for c in cmds]
    device = str(cmds[0].get("device", "")) if cmds else ""
    device = device or log.metadata.get("operator", "replay")
    return u_h, ended, device


#: Exceptions a payload of the wrong shape raises where the messages are read (a field missing, a string
#: where a number belongs ...): :func:`malformed` turns them into a message naming the file and the message.
SHAPE_ERRORS = (KeyError, IndexError, TypeError, ValueError, AttributeError)


def malformed(log: TrialLog, exc: BaseException, what: str) -> TrialFileError:
    """A :class:`TrialFileError` for a log whose messages do not have their schema's shape: it names the
    first message that fails its topic's JSON schema (looked for only now, when something failed), else the
    exception. ``what``: what could not be done (e.g. "the player cannot show it")."""
    for topic in (t for t in lf.CHANNELS if t in log.messages):
        for i, (t, payload) in enumerate(log.messages[topic]):
            found = lf.problems(topic, payload)
            if found:
                return TrialFileError(f"{log.path}: {topic} message #{i} at t = {t / 1e9:.3f} s does not fit its "
                                      f"schema {lf.CHANNELS[topic][0]} ({found[0]}): {what}")
    return TrialFileError(f"{log.path}: a message does not have the shape the log format gives it "
                          f"({type(exc).__name__}: {exc}): {what}")


def file_sha256(path: Path | str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def status_line(log: TrialLog) -> str:
    """'complete', or what is incomplete or damaged about the log."""
    if log.damaged:
        kept = "nothing" if log.gap_from_ns is None else f"t = {log.gap_from_ns / 1e9:.2f} s"
        return (f"damaged ({len(log.damage)} part(s) failed their integrity check and were dropped; "
                f"whole up to {kept})")
    if log.salvaged:
        last = "nothing" if log.last_log_time_ns is None else f"t = {log.last_log_time_ns / 1e9:.2f} s"
        return f"salvaged (the file was cut off; readable up to {last})"
    if not log.complete:
        return "incomplete (.partial: the trial did not end normally)"
    return "complete"


def _info(log: TrialLog, counterfactual_of: str | None = None) -> TrialInfo:
    md = log.metadata
    try:
        attempt = int(md.get("attempt", "1"))
    except ValueError:
        attempt = 1
    cf = md.get("counterfactual_of", "") if counterfactual_of is None else counterfactual_of
    return TrialInfo(pseudonym=md.get("pseudonym", "SIM"), attempt=attempt, counterfactual_of=cf)


def _seed(log: TrialLog) -> int:
    try:
        return int(log.metadata["seed"])
    except ValueError:
        raise TrialFileError(f"{log.path}: the logged seed {log.metadata['seed']!r} is not an integer") from None


# --------------------------------------------------------------------------------------------------
# Metrics
# --------------------------------------------------------------------------------------------------


def trial_metrics(log: TrialLog) -> tuple[dict, str]:
    """(metrics, where they come from): the logged /trial/outcome, or recomputed from the messages.

    Recomputed (no outcome: a salvaged or aborted log) by :func:`experiment.log.metrics.compute_metrics`,
    the analysis's own definitions. A log that ends before its time limit with the task not done has
    ``completed`` None and ``ended_by`` "unknown" (the trial was cut, not finished), and no completion time.
    """
    outcome = log.payloads(lf.TOPIC_OUTCOME)
    if outcome:
        beside = diagnostic_metrics(log_data(log, (lf.TOPIC_DIAGNOSTICS,)).topic(lf.TOPIC_DIAGNOSTICS))
        return {**outcome[-1], **beside}, "logged (/trial/outcome; beside λ_min from /controller/diagnostics)"
    md = log.metadata
    data = log_data(log, METRIC_TOPICS)
    recomputed = compute_metrics(data)
    m: dict[str, Any] = {"scenario": md.get("scenario", ""), "condition": md.get("condition", "")}
    cut = recomputed.cut_short
    m["completed"] = None if cut else recomputed.completed
    m["ended_by"] = "unknown" if cut else recomputed.ended_by
    m["duration_s"] = recomputed.duration_s
    m["time_limit_s"] = recomputed.time_limit_s if math.isfinite(recomputed.time_limit_s) else None
    for key, value in recomputed.values.items():
        if cut and key.startswith("completion_time"):
            continue
        if math.isfinite(value):
            m[key] = int(value) if key in COUNT_METRICS else value
    where = "recomputed from the messages"
    if len(data.topic(lf.TOPIC_OPERATOR_COMMAND)):
        where += f" (the log has no /trial/outcome; it ends at t = {recomputed.duration_s:.2f} s)"
    return m, where


METRIC_ROWS: tuple[tuple[str, str, str], ...] = (
    ("ended_by", "ended by", "{}"),
    ("completion_time_s", "completion time [s]", "{:.2f}"),
    ("completion_time_normalized", "completion time / limit", "{:.3f}"),
    ("duration_s", "duration [s]", "{:.2f}"),
    ("lambda_min_info_mean", "mean λ_min(P⁻¹)", "{:.2f}"),
    ("switches_activated", "switches activated", "{}"),
    ("tiles_real", "tiles visited, real robot", "{}"),
    ("tiles_estimated", "tiles visited, estimated (shown)", "{}"),
    ("tile_difference", "tiles estimated − real", "{:+d}"),
    ("estimated_passes_without_activation", "estimated passes, no activation", "{}"),
    ("estimation_error_mean_m", "mean estimation error [m]", "{:.4f}"),
    ("path_length_m", "path length [m]", "{:.2f}"),
    ("operator_effort", "operator effort ∫|u_h| dt [m]", "{:.2f}"),
    ("lambda_min_position_info_mean", "mean λ_min, position only [m⁻²]", "{:.2f}"),
    ("nees_mean", "mean NEES (3 if consistent)", "{:.2f}"),
    ("nees_median", "median NEES", "{:.2f}"),
    ("heading_error_mean_rad", "mean heading error [rad]", "{:.4f}"),
    ("cap_higher_task_fraction", "steps a higher task gave way", "{:.1%}"),
)
"""(key, label, format) of the metrics shown by inspect and counterfactual, in order."""


def format_metric(key: str, value: Any) -> str:
    if value is None:
        return "—"
    fmt = next((f for k, _, f in METRIC_ROWS if k == key), "{}")
    try:
        if isinstance(value, float) and not math.isfinite(value):
            return "—"
        return fmt.format(value)
    except (ValueError, TypeError):
        return str(value)


# --------------------------------------------------------------------------------------------------
# Comparison
# --------------------------------------------------------------------------------------------------


_MISSING = object()


def _show(v: Any) -> str:
    if v is _MISSING:
        return "<absent>"
    if isinstance(v, float):
        return repr(v)
    s = repr(v)
    return s if len(s) <= 120 else s[:117] + "..."


def first_field_difference(a: Any, b: Any, path: str = "") -> tuple[str, Any, Any] | None:
    """The first place where two decoded JSON values differ: (field path, value in a, value in b), or None.

    Exact: types must match (1 ≠ 1.0, True ≠ 1) and floats must be equal including the sign of zero.
    List items in a scene are named by their entity id, e.g. ``entities[3](estimated_robot).arrows[0]``.
    """
    if type(a) is not type(b):
        return path or "$", a, b
    if isinstance(a, dict):
        for k in a:
            sub = f"{path}.{k}" if path else k
            if k not in b:
                return sub, a[k], _MISSING
            d = first_field_difference(a[k], b[k], sub)
            if d is not None:
                return d
        for k in b:
            if k not in a:
                return (f"{path}.{k}" if path else k), _MISSING, b[k]
        return None
    if isinstance(a, list):
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            label = f"{path}[{i}]"
            if isinstance(x, dict) and isinstance(x.get("id"), str) and x.get("id"):
                label += f"({x['id']})"
            d = first_field_difference(x, y, label)
            if d is not None:
                return d
        if len(a) != len(b):
            i = min(len(a), len(b))
            return f"{path}[{i}]", (a[i] if i < len(a) else _MISSING), (b[i] if i < len(b) else _MISSING)
        return None
    if isinstance(a, float):
        if a == b and math.copysign(1.0, a) == math.copysign(1.0, b):
            return None
        return path or "$", a, b
    return None if a == b else (path or "$", a, b)


@dataclass(frozen=True)
class Difference:
    """The first message where the log and the re-simulation differ."""

    topic: str
    index: int  # position of the message on its topic (0-based)
    log_time_ns: int
    field: str  # a field path such as ``pose.position.x``; "log_time" or "(message)" for other kinds
    logged: Any
    resimulated: Any

    def describe(self) -> str:
        return (
            f"{self.topic} message #{self.index} at t = {self.log_time_ns / 1e9:.3f} s ({self.log_time_ns} ns), "
            f"field {self.field}: logged {_show(self.logged)}, re-simulated {_show(self.resimulated)}"
        )


def _is_abort_line(payload: dict) -> bool:
    return payload.get("level") == lf.LOG_LEVELS["FATAL"] and str(payload.get("message", "")).startswith(ABORT_PREFIX)


def _strip_abort(msgs: list[tuple[int, dict]]) -> tuple[list[tuple[int, dict]], str | None]:
    if msgs and _is_abort_line(msgs[-1][1]):
        return msgs[:-1], msgs[-1][1]["message"]
    return msgs, None


def _topic_order(topics: set[str]) -> list[str]:
    known = [t for t in lf.CHANNELS if t in topics]
    return known + sorted(topics - set(known))


def _message_difference(topic: str, i: int, logged: tuple[int, dict], resim: tuple[int, dict]) -> Difference | None:
    """How message #i of a topic differs between the log and the re-simulation (its time first), or None."""
    (ta, pa), (tb, pb) = logged, resim
    if ta != tb:
        return Difference(topic, i, ta, "log_time", ta, tb)
    f = first_field_difference(pa, pb)
    return None if f is None else Difference(topic, i, ta, f[0], f[1], f[2])


def _compare_topic(topic: str, a: list[tuple[int, dict]], b: list[tuple[int, dict]], prefix: bool
                   ) -> tuple[Difference | None, int]:
    """(the first difference on one topic, the number of differing messages): pairwise, then the surplus."""
    first: Difference | None = None
    n_diff = 0
    n = min(len(a), len(b))
    for i in range(n):
        d = _message_difference(topic, i, a[i], b[i])
        if d is not None:
            n_diff += 1
            first = first or d
    if len(a) > len(b):
        n_diff += len(a) - len(b)
        first = first or Difference(topic, n, a[n][0], "(message)", a[n][1], _MISSING)
    elif len(b) > len(a) and not prefix:
        n_diff += len(b) - len(a)
        first = first or Difference(topic, n, b[n][0], "(message)", _MISSING, b[n][1])
    return first, n_diff


def compare_logs(
    logged: dict[str, list[tuple[int, dict]]], resim: dict[str, list[tuple[int, dict]]], *, prefix: bool = False
) -> tuple[Difference | None, int, dict[str, int]]:
    """Compare two logs' messages topic by topic, in order.

    Returns (the earliest difference in log time, the number of differing messages, messages compared per
    topic). ``prefix``: the logged messages need only be the start of the re-simulated ones (a salvaged log).
    """
    topics = _topic_order(set(logged) | set(resim))
    diffs: list[Difference] = []
    n_diff = 0
    compared: dict[str, int] = {}
    for topic in topics:
        a, b = logged.get(topic, []), resim.get(topic, [])
        first, n = _compare_topic(topic, a, b, prefix)
        n_diff += n
        compared[topic] = min(len(a), len(b))
        if first is not None:
            diffs.append(first)
    order = {t: i for i, t in enumerate(topics)}
    best = min(diffs, key=lambda d: (d.log_time_ns, order[d.topic]), default=None)
    return best, n_diff, compared


# --------------------------------------------------------------------------------------------------
# Verify
# --------------------------------------------------------------------------------------------------


@dataclass
class VerifyResult:
    """The outcome of re-simulating a logged trial and comparing every message."""

    path: Path
    identical: bool
    first_difference: Difference | None
    differing_messages: int
    compared: dict[str, int]
    steps_logged: int
    notes: list[str] = field(default_factory=list)
    prefix_only: bool = False
    """True for a salvaged or .partial log: only what the log holds was compared."""

    @property
    def messages_compared(self) -> int:
        return sum(self.compared.values())

    def report(self) -> str:
        lines = []
        if self.identical:
            what = "the salvaged prefix: " if self.prefix_only else ""
            lines.append(
                f"{self.path.name}: identical — {what}{self.messages_compared} messages on {len(self.compared)} "
                f"topics ({self.steps_logged} control steps) re-simulate bit for bit"
            )
        else:
            lines.append(f"{self.path.name}: DIFFERENT — {self.differing_messages} message(s) differ; the first:")
            assert self.first_difference is not None
            lines.append("  " + self.first_difference.describe())
        lines.extend(f"  note: {n}" for n in self.notes)
        return "\n".join(lines)


def resimulate(
    log: TrialLog,
    out: Path,
    *,
    condition: str | None = None,
    device=None,
    info: TrialInfo | None = None,
    progress: Callable[[float, float], None] | None = None,
    fsync: bool = False,
) -> tuple[TrialResult | None, bool]:
    """Run the logged trial again into ``out`` from its protocol, seed and input stream.

    Returns (the result, or None if the input stream ran out first; whether it ran out).
    """
    protocol = logged_protocol(log)
    condition = condition or log.metadata["condition"]
    if condition not in CONDITIONS:
        raise TrialFileError(f"{log.path}: the logged condition {condition!r} is none of {', '.join(CONDITIONS)}")
    if device is None:
        u_h, ended, name = logged_inputs(log)
        device = ReplayDevice(u_h, ended, name=name)
    try:
        result = run_trial(
            protocol, condition, _seed(log), device, out=out,
            info=info or _info(log), progress=progress,
            wall_clock_start=log.metadata.get("wall_clock_start") or None, fsync=fsync,
        )
    except InputExhaustedError:
        return None, True
    return result, False


def build_notes(logged_version: str, this_build: str, *, identical: bool) -> list[str]:
    """What the builds say about the comparison: which build made the file, when it is not this one.

    A log made by another build that re-simulates differently may show a change of the software (issue
    #12), not damage; one made by this very build that differs points at the file (or the libraries).
    """
    if not logged_version:
        return []
    if logged_version != this_build:
        if identical:
            return [f"the file was made by navstudy {logged_version}; this is {this_build}, which re-simulates "
                    "it the same"]
        return [f"the file was made by navstudy {logged_version}; this is {this_build}: the difference may come "
                "from a change of the software since, rather than from damage to the file"]
    if not identical:
        return [f"the log was written by this very build ({this_build}): the difference is in the file "
                "(or in the libraries underneath, numpy and numba), not in navstudy"]
    return []


def _resimulated_messages(log: TrialLog, progress: Callable[[float, float], None] | None
                          ) -> tuple[dict[str, list[tuple[int, dict]]], bool]:
    """(the re-simulation's messages per topic, whether it wanted more input than was logged)."""
    with tempfile.TemporaryDirectory(prefix="navstudy-verify-") as td:
        out = Path(td) / "resimulated.mcap"
        _, exhausted = resimulate(log, out, progress=progress)
        written = out if out.exists() else partial_path(out)
        resim = read_trial(written)
    return dict(resim.messages), exhausted


STOPPED_ENDINGS = ("device_fault", "stall", "aborted")
"""``ended_by`` of a live trial stopped before its end (experiment.trial): its closing lines are not re-simulated."""


def _strip_stop(logged_msgs: dict) -> str | None:
    """Set aside the closing lines of a stopped live trial (its ERROR line on /events and its outcome)."""
    outcome = logged_msgs.get(lf.TOPIC_OUTCOME, [])
    if not outcome or outcome[-1][1].get("ended_by") not in STOPPED_ENDINGS:
        return None
    logged_msgs[lf.TOPIC_OUTCOME] = outcome[:-1]
    events = logged_msgs.get(lf.TOPIC_EVENTS, [])
    if events and str(events[-1][1].get("message", "")).startswith("trial stopped ("):
        logged_msgs[lf.TOPIC_EVENTS] = events[:-1]
    return f"{outcome[-1][1]['ended_by']}: {outcome[-1][1].get('reason', '')}"


def _comparable(log: TrialLog, resim_msgs: dict, exhausted: bool, steps: int) -> tuple[dict, dict, list[str]]:
    """(logged, re-simulated messages, notes): the abort lines of a cut trial and the closing lines of a
    stopped live trial are set aside, and said so; /live/timing (the wall clock's) is never compared."""
    logged_msgs = dict(log.messages)
    notes = []
    for topic in lf.ADDED_TOPICS:
        if topic not in logged_msgs and resim_msgs.pop(topic, None):
            notes.append(f"this build also writes {topic}, which the log predates (not compared)")
    if logged_msgs.pop(lf.TOPIC_LIVE_TIMING, None) is not None:
        notes.append(f"{lf.TOPIC_LIVE_TIMING} measures the wall clock of the live run (not compared)")
    resim_msgs.pop(lf.TOPIC_LIVE_TIMING, None)
    if exhausted:
        resim_msgs[lf.TOPIC_EVENTS], _ = _strip_abort(resim_msgs.get(lf.TOPIC_EVENTS, []))
    if log.salvaged or not log.complete:
        logged_msgs[lf.TOPIC_EVENTS], reason = _strip_abort(logged_msgs.get(lf.TOPIC_EVENTS, []))
        if reason:
            notes.append(f"the log ends with {reason!r} (not compared)")
        stop = _strip_stop(logged_msgs)
        if stop:
            notes.append(f"the live trial was stopped ({stop}); its closing lines are not compared")
    if log.damaged:
        gap = log.gap_from_ns if log.gap_from_ns is not None else -1
        logged_msgs = {topic: [m for m in msgs if m[0] < gap] for topic, msgs in logged_msgs.items()}
        notes.append(f"the log is damaged ({'; '.join(log.damage)}): compared only the messages before "
                     f"t = {max(gap, 0) / 1e9:.3f} s, where the first dropped part begins")
    elif log.salvaged:
        last = "nothing" if log.last_log_time_ns is None else f"t = {log.last_log_time_ns / 1e9:.3f} s"
        notes.append(f"the log is salvaged (cut off): compared the salvaged prefix only, {steps} control steps "
                     f"up to {last}; the re-simulation was fed the {steps} logged commands")
    elif not log.complete:
        notes.append(f"the log is .partial (the trial did not end normally): compared its {steps} control steps")
    elif exhausted:
        notes.append(f"the re-simulation wanted more than the {steps} logged operator commands")
    return logged_msgs, resim_msgs, notes


def verify(source: Path | str | TrialLog, *, progress: Callable[[float, float], None] | None = None) -> VerifyResult:
    """Re-simulate a logged trial and compare every message with the log (see the module docstring)."""
    log = _as_log(source)
    notes: list[str] = []
    md_sha = log.metadata.get("protocol_sha256", "")
    if md_sha and hashlib.sha256(log.metadata["protocol_toml"].encode("utf-8")).hexdigest() != md_sha:
        notes.append("the logged protocol_toml does not match the logged protocol_sha256")
    steps = len(log.messages.get(lf.TOPIC_OPERATOR_COMMAND, []))
    resim_msgs, exhausted = _resimulated_messages(log, progress)
    logged_msgs, resim_msgs, cut_notes = _comparable(log, resim_msgs, exhausted, steps)
    incomplete = log.salvaged or not log.complete
    first, n_diff, compared = compare_logs(logged_msgs, resim_msgs, prefix=incomplete)
    builds = build_notes(log.metadata.get("software_version", ""), build_id(), identical=first is None)
    return VerifyResult(log.path, first is None, first, n_diff, compared, steps, builds + notes + cut_notes,
                        prefix_only=incomplete)


# --------------------------------------------------------------------------------------------------
# Counterfactual
# --------------------------------------------------------------------------------------------------


class HeldReplayDevice:
    """Plays back a logged command stream, then holds u_h = 0 (not ended) once it runs out.

    ``held_steps`` counts the steps past the end of the stream; ``held_from_step`` is the first of them.
    """

    paced = False

    def __init__(self, u_h: list, ended: list, name: str):
        self.u_h, self.ended, self.name = u_h, ended, name
        self._k = 0
        self.held_steps = 0

    @property
    def held_from_step(self) -> int:
        return len(self.u_h)

    def read(self, obs: Observation) -> Command:
        k = self._k
        self._k += 1
        if k < len(self.u_h):
            return Command(np.array(self.u_h[k], dtype=float), bool(self.ended[k]))
        self.held_steps += 1
        return Command(np.zeros(2), False)

    def render_force(self, force: np.ndarray) -> None:
        pass

    def close(self) -> None:
        pass


COUNTERFACTUAL_CAVEAT = (
    "What this is: the operator's logged input (u_h at every control step, and the step at which they "
    "ended the trial, if they did) fed open loop to the controller under {cf}, with the same protocol and "
    "seed (the same plant and sensor noise draws). It is not a prediction of how this participant would "
    "have done under {cf}: the input was produced in reaction to what they saw and felt under {src}, and "
    "under {cf} they would have seen other things and moved differently. Read it as the controller's "
    "response to the same hand motion."
)


@dataclass
class CounterfactualResult:
    source: Path
    out: Path
    source_condition: str
    condition: str
    source_metrics: dict
    source_metrics_from: str
    metrics: dict
    steps: int
    logged_steps: int
    held_steps: int
    dt: float
    source_status: str
    notes: list[str] = field(default_factory=list)

    def report(self) -> str:
        src, cf = self.source_condition, self.condition
        lines = [
            f"counterfactual: the logged operator input of {self.source.name} ({src}) re-run under {cf}",
            f"  written to {self.out}",
            f"  (marked: counterfactual_of = SHA-256 of the source file; operator = replay:{self.source.name})",
            "",
        ]
        h_src, h_cf = f"{src} (logged)", f"{cf} (counterfactual)"
        keys = [k for k, _, _ in METRIC_ROWS if k in self.source_metrics or k in self.metrics]
        w0 = max(len(lbl) for k, lbl, _ in METRIC_ROWS if k in keys)
        w1 = max(len(h_src), 12)
        lines.append(f"  {'metric':<{w0}}  {h_src:>{w1}}  {h_cf:>{max(len(h_cf), 12)}}")
        for k, label, _ in METRIC_ROWS:
            if k not in keys:
                continue
            a = format_metric(k, self.source_metrics.get(k))
            b = format_metric(k, self.metrics.get(k))
            lines.append(f"  {label:<{w0}}  {a:>{w1}}  {b:>{max(len(h_cf), 12)}}")
        lines.append("")
        if self.source_metrics_from.startswith("recomputed"):
            lines.append(f"  the {src} column is {self.source_metrics_from}")
        if self.held_steps:
            lines.append(
                f"  the logged input stream ({self.logged_steps} steps, {self.logged_steps * self.dt:.2f} s) ended "
                f"before the counterfactual trial: u_h = 0 was held for the remaining {self.held_steps} steps "
                f"({self.held_steps * self.dt:.2f} s)"
            )
        lines.extend(f"  note: {n}" for n in self.notes)
        lines.append("")
        lines.append("  " + COUNTERFACTUAL_CAVEAT.format(src=src, cf=cf))
        return "\n".join(lines)


def counterfactual(
    source: Path | str,
    condition: str,
    out: Path | str,
    *,
    progress: Callable[[float, float], None] | None = None,
    fsync: bool = True,
) -> CounterfactualResult:
    """Re-run the logged operator input of ``source`` under ``condition``; write it to ``out`` (never overwritten).

    See the module docstring for what this does and does not mean.
    """
    source, out = Path(source), Path(out)
    if condition not in CONDITIONS:
        raise TrialFileError(f"unknown condition {condition!r}; the conditions are {', '.join(CONDITIONS)}")
    log = load_trial(source)
    if out.exists() or partial_path(out).exists():
        which = out if out.exists() else partial_path(out)
        raise TrialFileError(f"{which} exists: a trial file is never overwritten; choose another --out")
    if out.resolve() == source.resolve():
        raise TrialFileError(f"--out {out} is the source file itself")
    notes = []
    if condition == log.metadata["condition"]:
        notes.append(f"{condition} is the source's own condition: this is a re-simulation (see --verify)")
    if log.salvaged or not log.complete:
        notes.append(f"the source is {status_line(log)}: only its logged input was re-used")
    u_h, ended, _ = logged_inputs(log)
    device = HeldReplayDevice(u_h, ended, name=f"replay:{source.name}")
    protocol = logged_protocol(log)
    try:
        result, _ = resimulate(log, out, condition=get_condition(condition).name, device=device,
                               info=_info(log, counterfactual_of=file_sha256(source)), progress=progress,
                               fsync=fsync)
    except FileExistsError as e:
        raise TrialFileError(str(e)) from None
    assert result is not None  # HeldReplayDevice never runs out
    src_metrics, src_from = trial_metrics(log)
    return CounterfactualResult(
        source=source, out=out, source_condition=log.metadata["condition"], condition=condition,
        source_metrics=src_metrics, source_metrics_from=src_from, metrics=dict(result.outcome), steps=result.steps,
        logged_steps=len(u_h), held_steps=device.held_steps, dt=protocol.dt, source_status=status_line(log),
        notes=notes,
    )
