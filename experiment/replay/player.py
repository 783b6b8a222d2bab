"""Watching a logged trial: a self-contained HTML player, and a short GIF (matplotlib).

:func:`player_data` turns a trial log into compact JSON: per-step data (downsampled to at most
``max_frames`` frames: the estimated and the true pose, the controlled point, the CG-V arrow, the CG-H
force, λ_min(P⁻¹)), the path and the scenario's display state from the low-rate ``/scene`` messages
(``/path`` when a log has no path in its scene), the markers, the task events and the log lines.

:func:`write_html` writes one HTML file with that JSON embedded and a canvas player (no server, no
external assets, no network; the page, its script and its style are package data in
``experiment/replay/static/``, inlined at write time): play / pause, speed, a time slider, and a toggle between

* what the participant saw: the *estimated* robot, the path, the switches as displayed (the next one red,
  activated ones green) or the tiles shown visited (those the *estimated* robot passed), the controlled
  point, and in CG-V the feedback arrow (in CG-H the force on the hand, drawn dashed: felt, not seen);
* what really happened (toggled on top): the true robot and its trail, and the tiles the *real* robot
  visited (orange frames): a red tile without a frame was shown visited but never was.

Under the scene, λ_min(P⁻¹) over time with the events on the time line (switch activations; tile visits
shown, and real ones when toggled; the end); click or drag it to seek. ``#t=SECONDS&real=1`` in the URL
opens the player at that time with the real robot shown. A salvaged log plays as far as it goes, with a
notice.

:func:`write_gif` exports a short animation (≤ 200 frames) of the same scene with matplotlib (Agg) and
Pillow (:mod:`experiment.replay.gif`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import jinja2

from experiment.errors import UserError
from experiment.log import format as lf
from experiment.log.reader import TrialLog
from experiment.replay.verify import (
    METRIC_ROWS,
    SHAPE_ERRORS,
    format_metric,
    load_trial,
    logged_protocol,
    malformed,
    status_line,
    trial_metrics,
)
from experiment.world.configure import sensor_model

__all__ = ["GIF_MAX_FRAMES", "player_data", "player_html", "write_gif", "write_html"]

DEFAULT_MAX_FRAMES = 8000
"""Per-step data is downsampled to at most this many frames (8000 = a 400 s trial at 20 Hz, whole)."""

GIF_MAX_FRAMES = 200

TRAIL_S = 30.0
"""The true robot's trail is drawn strong for the last TRAIL_S seconds (fainter before, in the HTML player)."""

_STATIC = "experiment.replay.static"
"""The package holding the player's page (player.html, a jinja2 template), script and style."""


def _r(v: float, nd: int = 3) -> float:
    return round(float(v), nd)


def _sig(v: float, digits: int = 4) -> float:
    v = float(v)
    if v == 0.0 or not math.isfinite(v):
        return 0.0
    return round(v, max(0, digits - 1 - int(math.floor(math.log10(abs(v))))))


def _s(t_ns: int) -> float:
    """A log time in seconds, as the player shows it."""
    return _r(t_ns / 1e9, 4)


def _yaw(q: dict) -> float:
    return 2.0 * math.atan2(q["z"], q["w"])


def _xyt(p: dict) -> tuple[float, float, float]:
    pos, ori = p["pose"]["position"], p["pose"]["orientation"]
    return pos["x"], pos["y"], _yaw(ori)


def _xy(item: dict) -> list[float]:
    """The rounded (x, y) of a scene primitive's pose."""
    return [_r(item["pose"]["position"]["x"]), _r(item["pose"]["position"]["y"])]


def _switch_state(c: dict) -> str:
    if c["g"] > 0.5 and c["r"] < 0.5:
        return "2"  # activated (green)
    if c["r"] > 0.5 and c["g"] < 0.5:
        return "1"  # the next one (red)
    return "0"


def _entities(log: TrialLog):
    for t, upd in log.messages.get(lf.TOPIC_SCENE, []):
        for e in upd.get("entities", []):
            yield t, e


# --------------------------------------------------------------------------------------------------
# The player's data, step by step
# --------------------------------------------------------------------------------------------------


def _frame_indices(n: int, max_frames: int) -> tuple[list[int], int]:
    """(the steps shown, the stride): every stride-th step and always the last one."""
    stride = max(1, math.ceil(n / max(1, max_frames)))
    idx = list(range(0, n, stride))
    if n and idx[-1] != n - 1:
        idx.append(n - 1)
    return idx, stride


def _frames(log: TrialLog, idx: list[int], arrow_scale: float) -> dict:
    """Per shown step: time, estimated and true pose, controlled point, CG-V arrow, CG-H force, λ_min(P⁻¹).

    ``arrow`` / ``force`` are None when the trial never showed an arrow / never pushed the hand.
    """
    est_msgs = log.messages.get(lf.TOPIC_ESTIMATE_POSE, [])
    truth, state, cov, cmd = (dict(log.messages.get(topic, [])) for topic in (
        lf.TOPIC_TRUTH_POSE, lf.TOPIC_CONTROLLER_STATE, lf.TOPIC_COVARIANCE, lf.TOPIC_OPERATOR_COMMAND))
    f: dict[str, list] = {"t": [], "est": [], "tru": [], "usr": [], "arrow": [], "force": [], "lam": []}
    has_arrow = has_force = False
    for i in idx:
        t, p = est_msgs[i]
        f["t"].append(_s(t))
        x, y, th = _xyt(p)
        f["est"] += [_r(x), _r(y), _r(th)]
        tp = truth.get(t)
        x, y, th = _xyt(tp) if tp is not None else (x, y, th)
        f["tru"] += [_r(x), _r(y), _r(th)]
        has_arrow = _controller_frame(f, state.get(t), arrow_scale) or has_arrow
        c = cmd.get(t)
        force = c["force"] if c is not None else (0.0, 0.0)
        has_force = has_force or any(force)
        f["force"] += [_r(force[0]), _r(force[1])]
        cv = cov.get(t)
        f["lam"].append(_sig(cv["lambda_min_info"]) if cv is not None else (f["lam"][-1] if f["lam"] else 0.0))
    if not has_arrow:
        f["arrow"] = None
    if not has_force:
        f["force"] = None
    return f


def _controller_frame(f: dict[str, list], s: dict | None, arrow_scale: float) -> bool:
    """Append one step's controlled point and arrow (the last point again when the step has no state).

    Returns whether the arrow was shown in that step.
    """
    if s is None:
        f["usr"] += f["usr"][-2:] or [0.0, 0.0]
        f["arrow"] += [0.0, 0.0]
        return False
    f["usr"] += [_r(s["usr"][0]), _r(s["usr"][1])]
    if s["feedback_mode"] != "arrow":
        f["arrow"] += [0.0, 0.0]
        return False
    f["arrow"] += [_r(s["feedback"][0] * arrow_scale), _r(s["feedback"][1] * arrow_scale)]
    return True


@dataclass
class _Scene:
    """What the low-rate ``/scene`` messages show: path keyframes, markers, switches, tiles."""

    path_t: list[float] = field(default_factory=list)
    path_pts: list[list[float]] = field(default_factory=list)
    markers: list[list[float]] = field(default_factory=list)
    sw_pos: list[list[float]] = field(default_factory=list)
    sw_t: list[float] = field(default_factory=list)
    sw_state: list[str] = field(default_factory=list)
    tiles_pos: list[list[float]] = field(default_factory=list)
    tile_size: float = 0.45

    def points(self) -> list[list[float]]:
        return self.markers + self.sw_pos + self.tiles_pos


def _scene(log: TrialLog, protocol) -> _Scene:
    """The scene from ``/scene`` (the path strip, else ``/path``; the markers, else the protocol's)."""
    sc = _Scene()
    for t, e in _entities(log):
        eid = e.get("id")
        if eid == "path" and e.get("lines"):
            sc.path_t.append(_s(t))
            sc.path_pts.append([v for p in e["lines"][0]["points"] for v in (_r(p["x"]), _r(p["y"]))])
        elif eid == "markers" and not sc.markers:
            sc.markers = [_xy(s) for s in e["spheres"]]
        elif eid == "switches" and e.get("cubes"):
            if not sc.sw_pos:
                sc.sw_pos = [_xy(c) for c in e["cubes"]]
            st = "".join(_switch_state(c["color"]) for c in e["cubes"])
            if not sc.sw_state or sc.sw_state[-1] != st:
                sc.sw_t.append(_s(t))
                sc.sw_state.append(st)
        elif eid == "tiles" and e.get("cubes") and not sc.tiles_pos:
            sc.tiles_pos = [_xy(c) for c in e["cubes"]]
            sc.tile_size = float(e["cubes"][0]["size"]["x"])
    if not sc.path_t:
        for t, p in log.messages.get(lf.TOPIC_PATH, []):
            sc.path_t.append(_s(t))
            sc.path_pts.append([_r(v) for xy in p["samples"] for v in xy])
    if not sc.markers and protocol is not None:
        sc.markers = [[_r(x), _r(y)] for x, y in sensor_model(protocol).markers]
    return sc


def _task_events(log: TrialLog) -> tuple[list[list], dict[int, float], dict[int, float]]:
    """(events [t, kind, index, by], first visit time per tile shown, per tile really visited)."""
    events = []
    tiles_est: dict[int, float] = {}
    tiles_real: dict[int, float] = {}
    for t, e in log.messages.get(lf.TOPIC_TASK_EVENTS, []):
        if e["kind"] == "trial_started":
            continue
        ts = _s(t)
        if e["kind"] == "tile_visited":
            (tiles_est if e["by"] == "estimated" else tiles_real).setdefault(e["index"], ts)
        events.append([ts, e["kind"], e["index"], e["by"]])
    return events, tiles_est, tiles_real


def _log_lines(log: TrialLog) -> list[list]:
    """[t, level, text, real_only]: a tile visit by the real robot was not shown to the participant."""
    return [[_s(t), p.get("level", 2), p.get("message", ""),
             int(p.get("name") == "tile" and str(p.get("message", "")).endswith("by the real robot"))]
            for t, p in log.messages.get(lf.TOPIC_EVENTS, [])]


def _bounds(frames: dict, sc: _Scene, pad: float = 0.4) -> list[float]:
    """[x0, x1, y0, y1]: everything drawn, with a margin."""
    pts = sc.points()
    xs = frames["est"][0::3] + frames["tru"][0::3] + [p[0] for p in pts]
    ys = frames["est"][1::3] + frames["tru"][1::3] + [p[1] for p in pts]
    for path in sc.path_pts:
        xs += path[0::2]
        ys += path[1::2]
    if not xs:
        xs, ys = [-3.0, 3.0], [-3.0, 3.0]
    return [_r(b) for b in (min(xs) - pad, max(xs) + pad, min(ys) - pad, max(ys) + pad)]


def _meta(log: TrialLog, t_s: list[float], stride: int, steps: int) -> dict:
    """Who and what, the file's status (a notice for a salvaged or .partial log), the time line."""
    md = log.metadata
    try:
        time_limit = float(md.get("time_limit_s", "nan"))
    except ValueError:
        time_limit = float("nan")
    duration = t_s[-1] if t_s else 0.0
    notice = ""
    if log.salvaged or not log.complete:
        notice = (f"This log is {status_line(log)}: the player shows it as far as it goes "
                  f"({duration:.2f} s of {time_limit:g} s).")
    frame_dt = (t_s[1] - t_s[0]) if len(t_s) > 1 else 0.05
    keys = ("pseudonym", "scenario", "condition", "seed", "attempt", "operator", "software_version",
            "counterfactual_of")
    return {
        "file": log.path.name,
        **{k: md.get(k, "") for k in keys},
        "status": status_line(log),
        "notes": list(log.notes),
        "notice": notice,
        "time_limit": time_limit if math.isfinite(time_limit) else duration,
        "duration": duration,
        "frame_dt": _r(frame_dt, 4),
        "stride": stride,
        "steps": steps,
        "trail_s": TRAIL_S,
    }


def player_data(source: Path | str | TrialLog, *, max_frames: int = DEFAULT_MAX_FRAMES) -> dict:
    """The player's JSON data of a trial log (see the module docstring). A log whose messages do not have
    their schemas' shape raises :class:`~experiment.replay.verify.TrialFileError` naming the first such one."""
    log = source if isinstance(source, TrialLog) else load_trial(source)
    try:
        protocol = logged_protocol(log)
    except UserError:
        protocol = None
    try:
        return _player_data(log, protocol, max_frames)
    except SHAPE_ERRORS as exc:
        raise malformed(log, exc, "the player cannot show this log") from None


def _player_data(log: TrialLog, protocol, max_frames: int) -> dict:
    steps = len(log.messages.get(lf.TOPIC_ESTIMATE_POSE, []))
    idx, stride = _frame_indices(steps, max_frames)
    frames = _frames(log, idx, protocol.feedback.arrow_scale if protocol is not None else 1.0)
    sc = _scene(log, protocol)
    events, tiles_est, tiles_real = _task_events(log)
    metrics, metrics_from = trial_metrics(log)
    return {
        "meta": _meta(log, frames["t"], stride, steps),
        "bounds": _bounds(frames, sc),
        "frames": frames,
        "path": {"t": sc.path_t, "pts": sc.path_pts},
        "markers": sc.markers,
        "switches": {"pos": sc.sw_pos, "t": sc.sw_t, "state": sc.sw_state} if sc.sw_pos else None,
        "tiles": {"pos": sc.tiles_pos, "size": _r(sc.tile_size), "est": [[i, t] for i, t in tiles_est.items()],
                  "real": [[i, t] for i, t in tiles_real.items()]} if sc.tiles_pos else None,
        "events": events,
        "log": _log_lines(log),
        "metrics": [[label, format_metric(k, metrics[k])] for k, label, _ in METRIC_ROWS if k in metrics],
        "metrics_from": metrics_from,
    }


# --------------------------------------------------------------------------------------------------
# The HTML file
# --------------------------------------------------------------------------------------------------


def _embed(data: dict) -> str:
    text = json.dumps(data, separators=(",", ":"), ensure_ascii=False, allow_nan=False)
    # nothing in the JSON may close the <script> element or open a comment
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def _static(name: str) -> str:
    return resources.files(_STATIC).joinpath(name).read_text(encoding="utf-8")


def _inline(text: str, element: str) -> str:
    """Text to inline, as is, in a <script> or <style> element: it must not end the element or open a comment."""
    if f"</{element}" in text.lower() or "<!--" in text:
        raise ValueError(f"the player's {element} cannot be inlined: it contains </{element} or <!--")
    return text


def player_html(data: dict) -> str:
    """The self-contained player page of :func:`player_data`'s data (page, script, style and data inlined)."""
    m = data["meta"]
    env = jinja2.Environment(autoescape=True, undefined=jinja2.StrictUndefined, keep_trailing_newline=True)
    template = env.from_string(_static("player.html"))
    return template.render(
        title=f"navstudy replay — {m['pseudonym']} · {m['scenario']} · {m['condition']} · seed {m['seed']}",
        style=_inline(_static("player.css"), "style"),
        script=_inline(_static("player.js"), "script"),
        data=_inline(_embed(data), "script"),
    )


def write_html(source: Path | str | TrialLog, out: Path | str | None = None, *,
               max_frames: int = DEFAULT_MAX_FRAMES) -> Path:
    """Write the HTML player of a trial log (default: ``FILE.html`` beside the log). Returns its path."""
    log = source if isinstance(source, TrialLog) else load_trial(source)
    out = Path(out) if out is not None else log.path.with_suffix(".html")
    if out.resolve() == log.path.resolve():
        raise UserError(f"--html {out} is the trial log itself")
    text = player_html(player_data(log, max_frames=max_frames))
    try:
        out.write_text(text, encoding="utf-8")
    except OSError as e:
        raise UserError(f"cannot write {out}: {e.strerror or e}") from None
    return out


def write_gif(source: Path | str | TrialLog, out: Path | str, *, frames: int = 150, fps: int = 10,
              real: bool = True, dpi: int = 72) -> Path:
    """Write a short animation (≤ ``GIF_MAX_FRAMES`` frames, evenly spaced over the trial) to ``out``.

    The participant's view (estimated robot, path, switches / tiles shown visited, controlled point,
    arrow) and, with ``real``, the true robot and its trail; λ_min(P⁻¹) under the scene with a cursor.
    """
    from experiment.replay.gif import render_gif

    log = source if isinstance(source, TrialLog) else load_trial(source)
    out = Path(out)
    if out.suffix.lower() != ".gif":
        raise UserError(f"--gif {out}: the animation is a GIF file: give a name ending in .gif")
    data = player_data(log, max_frames=4000)
    if not data["frames"]["t"]:
        raise UserError(f"{log.path}: no per-step messages to animate")
    n = max(1, min(int(frames), GIF_MAX_FRAMES, len(data["frames"]["t"])))
    try:
        render_gif(data, out, frames=n, fps=fps, real=real, dpi=dpi, trail_s=TRAIL_S)
    except OSError as e:
        raise UserError(f"cannot write {out}: {e.strerror or e}") from None
    return out
