"""A trial's metrics, recomputed from its logged messages: one definition for the analysis, inspect and replay.

:func:`compute_metrics` takes the messages of a trial log as columns (:class:`LogData`: a
:class:`Topic` per topic, times in ns and decoded payloads) and recomputes each metric from the
per-step messages and the task events; the ``/trial/outcome`` message, when there is one, is only
cross-checked, and every disagreement becomes a note. :func:`log_data` turns a
:class:`experiment.log.recording.TrialLog` (any log the project reads, salvaged ones too) into that form;
:mod:`analysis.logread` builds it faster for finished files.

Metric definitions (one control step = the median spacing of the per-step messages):

``completion_time_s``
    #1 (power grid): log time of the ``switch_activated`` event that turns on the last of the
    switches (4, or as many as the protocol lists); #2 (monitoring): log time of the ``operator_ended``
    event (or of the first ``/operator/command`` with ``ended``); otherwise — or if a ``time_limit``
    event comes first — the time limit (metadata ``time_limit_s``).
``completion_time_normalized``
    completion_time_s ÷ time limit (metadata ``time_limit_s``), in [0, 1].
``lambda_min_info_mean``
    mean over the ``/estimate/covariance`` messages (one per control step, so the sample mean is the
    time mean) of ``lambda_min_info``; each is checked against 1 / λ_max(P) of the logged P.
``switches_activated``
    distinct switches with a ``switch_activated`` event not marked ``by: estimated`` (#1; empty for #2).
``tiles_real``, ``tiles_estimated``, ``tile_difference``
    distinct tiles with a ``tile_visited`` event by the real / the estimated robot, and
    estimated − real (#2; empty for #1).
``estimation_error_mean_m``
    mean over the steps of ‖true − estimated position‖ (``/truth/pose`` vs ``/estimate/pose`` at equal
    log times).
``path_length_m``
    Σ ‖Δ true position‖ over the steps (the real robot).
``operator_effort``
    ∫‖u_h‖ dt with each command held for its step: Σ ‖u_h,k‖ (t_{k+1} − t_k), the last command for
    one control step.
``lambda_min_position_info_mean``, ``nees_mean``, ``nees_median``, ``heading_error_mean_rad``
    from ``/controller/diagnostics``: the mean of 1/λ_max(P_xy) (the information about the position alone —
    λ_min(P⁻¹) mixes m⁻² with rad⁻²), the mean and median NEES eᵀP⁻¹e (3 for a consistent filter; an
    overconfident filter reports a high λ_min(P⁻¹) with a large true error), the mean heading error.
``cap_higher_task_fraction``
    the share of control steps in which the speed cap made a task of Problem 1 give way (``cap_task`` 1–4).

Cross-check tolerances: counts exactly; completion times within one control step (the outcome may
interpolate the event time inside the step); everything else to a relative 1e-6.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from experiment.log import format as lf
from experiment.protocol import SCENARIOS, Layout, PowerGridConfig, ProtocolError, parse_protocol, scenario_kind

if TYPE_CHECKING:
    from experiment.log.trial_log import TrialLog


@dataclass
class Topic:
    """The messages of one topic: ``times`` (int64 ns, ascending) and the decoded ``payloads``."""

    times: np.ndarray
    payloads: list[dict]

    def __len__(self) -> int:
        return len(self.payloads)


@dataclass
class LogData:
    """The topics of one trial log as columns. ``reader``: which reader built it (``"fast"``: the
    analysis's, ``"read_trial"``: :func:`experiment.log.recording.read_trial`)."""

    path: Path
    metadata: dict[str, str]
    topics: dict[str, Topic]
    complete: bool
    salvaged: bool
    notes: list[str] = field(default_factory=list)
    reader: str = "fast"

    def topic(self, name: str) -> Topic:
        return self.topics.get(name) or Topic(np.zeros(0, dtype=np.int64), [])


#: The topics :func:`compute_metrics` reads.
METRIC_TOPICS: tuple[str, ...] = (
    lf.TOPIC_TRUTH_POSE,
    lf.TOPIC_ESTIMATE_POSE,
    lf.TOPIC_COVARIANCE,
    lf.TOPIC_OPERATOR_COMMAND,
    lf.TOPIC_TASK_EVENTS,
    lf.TOPIC_OUTCOME,
    lf.TOPIC_DIAGNOSTICS,
)


def log_data(log: TrialLog, topics: Iterable[str] | None = None) -> LogData:
    """The messages of a :class:`~experiment.log.recording.TrialLog` (all topics, or ``topics``) as columns."""
    wanted = None if topics is None else frozenset(topics)
    out: dict[str, Topic] = {}
    for name, msgs in log.messages.items():
        if msgs and (wanted is None or name in wanted):
            out[name] = Topic(np.fromiter((t for t, _ in msgs), np.int64, len(msgs)), [p for _, p in msgs])
    return LogData(
        path=Path(log.path),
        metadata=dict(log.metadata),
        topics=out,
        complete=log.complete,
        salvaged=log.salvaged,
        notes=list(log.notes),
        reader="read_trial",
    )


POWER_GRID = SCENARIOS["power_grid"].name
MONITORING = SCENARIOS["infrastructure_monitoring"].name
#: The paper's time limits (Sec. V) by scenario kind, used only when a log has no ``time_limit_s``.
DEFAULT_TIME_LIMITS = {s.kind: s.paper_time_limit_s for s in SCENARIOS.values()}
#: The number of switches of the protocol default (the paper's 4), used when a log has no readable protocol.
DEFAULT_SWITCHES = len(PowerGridConfig().switches)

METRICS: tuple[str, ...] = (
    "completion_time_s",
    "completion_time_normalized",
    "lambda_min_info_mean",
    "switches_activated",
    "tiles_real",
    "tiles_estimated",
    "tile_difference",
    "estimation_error_mean_m",
    "path_length_m",
    "operator_effort",
    # beside λ_min(P⁻¹), from /controller/diagnostics (NaN for files made before it existed)
    "lambda_min_position_info_mean",
    "nees_mean",
    "nees_median",
    "heading_error_mean_rad",
    "cap_higher_task_fraction",
)

# --------------------------------------------------------------------------------------------------
# the scenario layout from the protocol text in the metadata


def protocol_layout(toml_text: str, scenario: str = "") -> Layout:
    """The switches and tiles of the protocol a trial ran under (its ``protocol_toml`` metadata).

    The text is parsed as a protocol (:func:`experiment.protocol.parse_protocol`) and the layout is its
    scenario's section (:meth:`experiment.protocol.PowerGridConfig.layout`,
    :meth:`experiment.protocol.MonitoringConfig.centres`) — the very geometry the trial loop used. No text
    gives an empty layout; text that is not a valid protocol gives an empty layout whose ``source`` says
    why. ``scenario`` (the metadata's) is only compared with the protocol's own.
    """
    if not toml_text or not toml_text.strip():
        return Layout()
    try:
        protocol = parse_protocol(toml_text, "protocol_toml")
    except ProtocolError as exc:
        return Layout(source=f"no layout: {str(exc).splitlines()[0]}")
    source = "protocol_toml"
    if scenario and scenario_kind(scenario) != protocol.kind.kind:
        source += f" (a {protocol.scenario} protocol; the metadata says {scenario!r})"
    return protocol.task.layout(source)


# --------------------------------------------------------------------------------------------------
# metrics of one trial


@dataclass
class Events:
    """The ``/task/events`` of a trial as columns (times in s)."""

    t: np.ndarray
    kind: list[str]
    index: np.ndarray
    by: list[str]
    x: np.ndarray
    y: np.ndarray

    @classmethod
    def of(cls, topic: Topic) -> Events:
        p = topic.payloads
        return cls(
            t=topic.times.astype(float) / 1e9,
            kind=[str(e.get("kind", "")) for e in p],
            index=np.fromiter((int(e.get("index", -1)) for e in p), int, len(p)),
            by=[str(e.get("by", "")) for e in p],
            x=np.fromiter((float(e.get("x", math.nan)) for e in p), float, len(p)),
            y=np.fromiter((float(e.get("y", math.nan)) for e in p), float, len(p)),
        )

    def mask(self, kind: str, by: str | None = None) -> np.ndarray:
        k = np.array([v == kind for v in self.kind], dtype=bool)
        if by is not None:
            k &= np.array([v == by for v in self.by], dtype=bool)
        return k


def pose_positions(topic: Topic) -> np.ndarray:
    """(n, 2) x, y of foxglove.PoseInFrame payloads."""
    out = np.empty((len(topic), 2))
    for i, p in enumerate(topic.payloads):
        pos = p["pose"]["position"]
        out[i, 0] = pos["x"]
        out[i, 1] = pos["y"]
    return out


def _step(*topics: Topic) -> float:
    for t in topics:
        if len(t) >= 2:
            d = np.diff(t.times)
            d = d[d > 0]
            if d.size:
                return float(np.median(d)) / 1e9
    return math.nan


def _float(md: dict[str, str], key: str) -> float | None:
    try:
        v = float(md.get(key, ""))
    except ValueError:
        return None
    return v if math.isfinite(v) else None


@dataclass
class TrialMetrics:
    """The recomputed metrics (``values``: METRICS → float, NaN where not applicable), what ended the
    trial, and the notes (disagreements with /trial/outcome, missing topics, …). ``cut_short``: the
    log ends before the time limit with the task not done (a killed or truncated trial), or the task is
    not done and the limit is unknown (the end cannot be told from a cut)."""

    values: dict[str, float]
    completed: bool
    ended_by: str
    time_limit_s: float
    steps: int
    duration_s: float
    notes: list[str] = field(default_factory=list)
    cut_short: bool = False


def running_sum(values: np.ndarray) -> float:
    """Σ of ``values`` added one after the other, in order: the trial loop's accumulation, so that its
    outcome and the metrics recomputed from its log are the same function of the same numbers."""
    total = 0.0
    for x in np.asarray(values, dtype=float).ravel().tolist():
        total += x
    return total


def mean_estimation_error(true_xy: np.ndarray, est_xy: np.ndarray) -> float:
    """``estimation_error_mean_m``: the mean of ‖true − estimated position‖ over the steps (NaN for none)."""
    err = np.hypot(*(np.asarray(true_xy, float) - np.asarray(est_xy, float)).reshape(-1, 2).T)
    return running_sum(err) / err.size if err.size else math.nan


def path_length(true_xy: np.ndarray) -> float:
    """``path_length_m``: Σ ‖Δ true position‖ between consecutive steps (0 for fewer than two)."""
    xy = np.asarray(true_xy, float).reshape(-1, 2)
    return running_sum(np.hypot(*np.diff(xy, axis=0).T)) if len(xy) > 1 else 0.0


def operator_effort(u_h: np.ndarray, step_s: np.ndarray) -> float:
    """``operator_effort``: ∫‖u_h‖ dt with each command held for its step, Σ ‖u_h,k‖ Δt_k."""
    u = np.asarray(u_h, float).reshape(-1, 2)
    return running_sum(np.hypot(u[:, 0], u[:, 1]) * np.asarray(step_s, float))


def compute_metrics(log: LogData) -> TrialMetrics:
    """Recompute a trial's metrics from its messages (definitions: module docstring)."""
    md = log.metadata
    scenario = md.get("scenario", "")
    kind = scenario_kind(scenario)
    notes: list[str] = []
    if kind == "unknown":
        notes.append(f"unknown scenario {scenario!r}: switches and tiles both counted, either may end it")
    cmd = log.topic(lf.TOPIC_OPERATOR_COMMAND)
    outcome_topic = log.topic(lf.TOPIC_OUTCOME)
    outcome = outcome_topic.payloads[-1] if len(outcome_topic) else None
    step = _step(log.topic(lf.TOPIC_COVARIANCE), log.topic(lf.TOPIC_TRUTH_POSE), log.topic(lf.TOPIC_ESTIMATE_POSE),
                 cmd)
    v: dict[str, float] = dict.fromkeys(METRICS, math.nan)
    limit = _time_limit(md, kind, outcome, notes)
    done_t, ended_by = _task_end(log, kind, scenario, step, limit, v, notes)
    completed = done_t is not None
    v["completion_time_s"] = min(done_t, limit) if completed else limit
    v["completion_time_normalized"] = v["completion_time_s"] / limit if limit > 0 else math.nan
    last = max((int(t.times[-1]) for t in log.topics.values() if len(t)), default=0) / 1e9
    cut_short = not completed and (
        not math.isfinite(limit) or last < limit - 1.5 * (step if math.isfinite(step) else 0.0) - 1e-9
    )
    if cut_short and not math.isfinite(limit):
        notes.append(f"the log ends at {last:.3f} s with no done event and no known time limit: cut or not is unknown")
    elif cut_short:
        notes.append(f"the log ends at {last:.3f} s, before the time limit ({limit:g} s), with no done event")
    _estimation_metrics(log, v, notes)
    _motion_metrics(log, step, v, notes)
    v.update(diagnostic_metrics(log.topic(lf.TOPIC_DIAGNOSTICS)))
    if outcome is None:
        notes.append("no /trial/outcome message: nothing to cross-check")
    else:
        notes += _cross_check(v, completed, limit, step, outcome)
    return TrialMetrics(values=v, completed=completed, ended_by=ended_by, time_limit_s=limit,
                        steps=len(log.topic(lf.TOPIC_COVARIANCE)) or len(log.topic(lf.TOPIC_TRUTH_POSE)),
                        duration_s=last, notes=notes, cut_short=cut_short)


def _time_limit(md: dict[str, str], kind: str, outcome: dict | None, notes: list[str]) -> float:
    """The trial's time limit: the metadata's, else the outcome's, else the paper's (said in ``notes``)."""
    limit = _float(md, "time_limit_s")
    if limit is None and outcome is not None and isinstance(outcome.get("time_limit_s"), int | float):
        limit = float(outcome["time_limit_s"])
        notes.append("no time_limit_s in the metadata: took the one of /trial/outcome")
    if limit is None or limit <= 0:
        limit = DEFAULT_TIME_LIMITS.get(kind, math.nan)
        notes.append(f"no usable time limit in the log: used the paper's {limit:g} s")
    return limit


def _switches_done(events: Events, layout: Layout, kind: str, v: dict, notes: list[str]) -> float | None:
    """#1: the real robot's distinct switches (into ``v``); the time the last of them turned on, or None."""
    m = events.mask("switch_activated") & ~events.mask("switch_activated", "estimated")  # the real robot's
    n_sw = len(layout.switches) if layout.switches is not None else DEFAULT_SWITCHES
    idx, t = events.index[m], events.t[m]
    first = np.unique(idx, return_index=True)[1]
    v["switches_activated"] = float(first.size)
    if kind == "power_grid" and any(events.mask("operator_ended")):
        notes.append("an operator_ended event in scenario #1 (which only the switches or the limit end)")
    return float(np.sort(t[first])[n_sw - 1]) if first.size >= n_sw else None


def _operator_end(events: Events, cmd: Topic, v: dict, notes: list[str]) -> float | None:
    """#2: the tiles by the real and the estimated robot (into ``v``); when the operator ended it, or None."""
    for who, col in (("real", "tiles_real"), ("estimated", "tiles_estimated")):
        v[col] = float(np.unique(events.index[events.mask("tile_visited", who)]).size)
    v["tile_difference"] = v["tiles_estimated"] - v["tiles_real"]
    m = events.mask("operator_ended")
    t_end = float(events.t[m].min()) if m.any() else None
    if t_end is None and len(cmd):
        ended = np.fromiter((bool(p.get("ended", False)) for p in cmd.payloads), bool, len(cmd))
        if ended.any():
            t_end = float(cmd.times[int(np.argmax(ended))]) / 1e9
            notes.append("no operator_ended event: took the /operator/command step with ended = true")
    return t_end


def _task_end(log: LogData, kind: str, scenario: str, step: float, limit: float, v: dict,
              notes: list[str]) -> tuple[float | None, str]:
    """(when the task was done or None, what ended the trial), the scenario's counts put into ``v``."""
    events = Events.of(log.topic(lf.TOPIC_TASK_EVENTS))
    done_t: float | None = None
    ended_by = "time_limit"
    if kind in ("power_grid", "unknown"):
        layout = protocol_layout(log.metadata.get("protocol_toml", ""), scenario)
        done_t = _switches_done(events, layout, kind, v, notes)
        ended_by = "completed" if done_t is not None else ended_by
    if kind in ("monitoring", "unknown"):
        t_end = _operator_end(events, log.topic(lf.TOPIC_OPERATOR_COMMAND), v, notes)
        if t_end is not None and (done_t is None or t_end < done_t):
            done_t, ended_by = t_end, "operator"
    limit_hit = events.mask("time_limit")
    if done_t is not None and limit_hit.any() and float(events.t[limit_hit].min()) < done_t:
        done_t, ended_by = None, "time_limit"
    if done_t is not None and done_t > limit + (step if math.isfinite(step) else 0.0) + 1e-9:
        notes.append(f"the task was done at {done_t:.3f} s, after the time limit ({limit:g} s): counted as the limit")
        done_t, ended_by = None, "time_limit"
    return done_t, ended_by


def _lambda_metrics(cov: Topic, v: dict, notes: list[str]) -> None:
    """``lambda_min_info_mean``, each logged λ_min checked against 1 / λ_max(P) of the logged P."""
    lam = np.fromiter((float(p["lambda_min_info"]) for p in cov.payloads), float, len(cov))
    v["lambda_min_info_mean"] = float(lam.mean())
    try:
        P = np.array([p["P"] for p in cov.payloads], dtype=float).reshape(-1, 3, 3)
        from_p = 1.0 / np.linalg.eigvalsh(0.5 * (P + P.transpose(0, 2, 1)))[:, -1]
        bad = ~np.isclose(lam, from_p, rtol=1e-6, atol=1e-12)
        if bad.any():
            i = int(np.argmax(bad))
            notes.append(
                f"lambda_min_info disagrees with 1/λ_max(P) at {int(bad.sum())} of {lam.size} steps "
                f"(first at {cov.times[i] / 1e9:.3f} s: {lam[i]:.6g} vs {from_p[i]:.6g}); the logged values are used"
            )
    except (KeyError, ValueError, TypeError, np.linalg.LinAlgError) as exc:
        notes.append(f"the logged P could not be checked ({type(exc).__name__}: {exc})")


def _estimation_metrics(log: LogData, v: dict, notes: list[str]) -> None:
    """``lambda_min_info_mean`` and ``estimation_error_mean_m`` into ``v``."""
    cov, truth, est = (log.topic(t) for t in (lf.TOPIC_COVARIANCE, lf.TOPIC_TRUTH_POSE, lf.TOPIC_ESTIMATE_POSE))
    if len(cov):
        _lambda_metrics(cov, v, notes)
    else:
        notes.append(f"no {lf.TOPIC_COVARIANCE} messages: lambda_min_info_mean is missing")
    if not (len(truth) and len(est)):
        notes.append("a pose topic is missing: estimation_error_mean_m is missing")
        return
    pt, pe = pose_positions(truth), pose_positions(est)
    if not (truth.times.size == est.times.size and np.array_equal(truth.times, est.times)):
        _, it, ie = np.intersect1d(truth.times, est.times, assume_unique=False, return_indices=True)
        pt, pe = pt[it], pe[ie]
        notes.append(f"the two pose topics share {it.size} of {len(truth)}/{len(est)} log times")
    v["estimation_error_mean_m"] = mean_estimation_error(pt, pe)


DIAGNOSTIC_METRICS = ("lambda_min_position_info_mean", "nees_mean", "nees_median", "heading_error_mean_rad",
                      "cap_higher_task_fraction")


def diagnostic_metrics(diag: Topic) -> dict[str, float]:
    """What a reader needs beside λ_min(P⁻¹), from /controller/diagnostics ({} for a file without it): the
    position-only information, the filter's consistency (NEES: mean, and median against its heavy tail),
    the heading error, and the share of steps in which the speed cap made a task of Problem 1 give way."""
    if not len(diag):
        return {}
    col = {k: np.array([float(p[k]) for p in diag.payloads]) for k in
           ("lambda_min_position_info", "nees", "heading_error_rad", "cap_task")}
    return {
        "lambda_min_position_info_mean": float(col["lambda_min_position_info"].mean()),
        "nees_mean": float(col["nees"].mean()),
        "nees_median": float(np.median(col["nees"])),
        "heading_error_mean_rad": float(col["heading_error_rad"].mean()),
        "cap_higher_task_fraction": float(((col["cap_task"] >= 1) & (col["cap_task"] <= 4)).mean()),
    }


def _motion_metrics(log: LogData, step: float, v: dict, notes: list[str]) -> None:
    """``path_length_m`` and ``operator_effort`` into ``v``."""
    truth, cmd = log.topic(lf.TOPIC_TRUTH_POSE), log.topic(lf.TOPIC_OPERATOR_COMMAND)
    if len(truth):
        v["path_length_m"] = path_length(pose_positions(truth))
    if not len(cmd):
        notes.append(f"no {lf.TOPIC_OPERATOR_COMMAND} messages: operator_effort is missing")
        return
    u = np.array([p["u_h"] for p in cmd.payloads], dtype=float).reshape(-1, 2)
    dt = np.empty(len(cmd))
    dt[:-1] = np.diff(cmd.times) / 1e9
    dt[-1] = step if math.isfinite(step) else 0.0
    v["operator_effort"] = operator_effort(u, dt)


#: The metrics that are counts (whole numbers; compared exactly).
COUNT_METRICS = ("switches_activated", "tiles_real", "tiles_estimated", "tile_difference")


def _cross_check(v: dict[str, float], completed: bool, limit: float, step: float, outcome: dict) -> list[str]:
    """Notes for every value of /trial/outcome that differs from the recomputed one."""
    out = []
    tol_t = (step if math.isfinite(step) else 0.0) + 1e-9
    if isinstance(outcome.get("completed"), bool) and outcome["completed"] != completed:
        out.append(f"/trial/outcome says completed = {outcome['completed']}, recomputed {completed}")
    lim = outcome.get("time_limit_s")
    if isinstance(lim, int | float) and not math.isclose(lim, limit, rel_tol=1e-9):
        out.append(f"/trial/outcome says time_limit_s = {lim:g}, the metadata {limit:g}")
    for key in METRICS:
        mine = v[key]
        theirs = outcome.get(key)
        if math.isnan(mine) or theirs is None or isinstance(theirs, bool) or not isinstance(theirs, int | float):
            continue
        if key in COUNT_METRICS:
            same = float(theirs) == mine
        elif key == "completion_time_s":
            same = abs(theirs - mine) <= tol_t
        elif key == "completion_time_normalized":
            same = abs(theirs - mine) <= tol_t / limit
        else:
            same = math.isclose(theirs, mine, rel_tol=1e-6, abs_tol=1e-9)
        if not same:
            out.append(
                f"/trial/outcome says {key} = {theirs:.6g}, recomputed {mine:.6g} (the recomputed value is used)"
            )
    return out
