"""Watching a logged trial: a self-contained HTML player, and a short GIF (matplotlib).

:func:`player_data` turns a trial log into compact JSON: per-step data (downsampled to at most
``max_frames`` frames: the estimated and the true pose, the controlled point, the CG-V arrow, the CG-H
force, λ_min(P⁻¹)), the path and the scenario's display state from the low-rate ``/scene`` messages
(``/path`` when a log has no path in its scene), the markers, the task events and the log lines.

:func:`write_html` writes one HTML file with that JSON embedded and a canvas player (no server, no
external assets, no network): play / pause, speed, a time slider, and a toggle between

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
Pillow.
"""

from __future__ import annotations

import html
import json
import math
import re
from bisect import bisect_right
from pathlib import Path

import numpy as np

from experiment.errors import UserError
from experiment.log import format as lf
from experiment.log.recording import TrialLog
from experiment.replay.verify import METRIC_ROWS, format_metric, load_trial, logged_protocol, status_line, trial_metrics

__all__ = ["GIF_MAX_FRAMES", "player_data", "player_html", "write_gif", "write_html"]

DEFAULT_MAX_FRAMES = 8000
"""Per-step data is downsampled to at most this many frames (8000 = a 400 s trial at 20 Hz, whole)."""

GIF_MAX_FRAMES = 200

TRAIL_S = 30.0
"""The true robot's trail is drawn strong for the last TRAIL_S seconds (fainter before, in the HTML player)."""


def _r(v: float, nd: int = 3) -> float:
    return round(float(v), nd)


def _sig(v: float, digits: int = 4) -> float:
    v = float(v)
    if v == 0.0 or not math.isfinite(v):
        return 0.0
    return round(v, max(0, digits - 1 - int(math.floor(math.log10(abs(v))))))


def _yaw(q: dict) -> float:
    return 2.0 * math.atan2(q["z"], q["w"])


def _xyt(p: dict) -> tuple[float, float, float]:
    pos, ori = p["pose"]["position"], p["pose"]["orientation"]
    return pos["x"], pos["y"], _yaw(ori)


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


def player_data(source: Path | str | TrialLog, *, max_frames: int = DEFAULT_MAX_FRAMES) -> dict:
    """The player's JSON data of a trial log (see the module docstring)."""
    log = source if isinstance(source, TrialLog) else load_trial(source)
    md = log.metadata
    est_msgs = log.messages.get(lf.TOPIC_ESTIMATE_POSE, [])
    truth = dict(log.messages.get(lf.TOPIC_TRUTH_POSE, []))
    state = dict(log.messages.get(lf.TOPIC_CONTROLLER_STATE, []))
    cov = dict(log.messages.get(lf.TOPIC_COVARIANCE, []))
    cmd = dict(log.messages.get(lf.TOPIC_OPERATOR_COMMAND, []))
    try:
        protocol = logged_protocol(log)
    except UserError:
        protocol = None
    arrow_scale = protocol.feedback.arrow_scale if protocol is not None else 1.0
    condition = md.get("condition", "")
    n = len(est_msgs)
    stride = max(1, math.ceil(n / max(1, max_frames)))
    idx = list(range(0, n, stride))
    if n and idx[-1] != n - 1:
        idx.append(n - 1)
    t_s, est, tru, usr, arrow, force, lam = [], [], [], [], [], [], []
    has_arrow = has_force = False
    for i in idx:
        t, p = est_msgs[i]
        t_s.append(_r(t / 1e9, 4))
        x, y, th = _xyt(p)
        est += [_r(x), _r(y), _r(th)]
        tp = truth.get(t)
        x, y, th = _xyt(tp) if tp is not None else (x, y, th)
        tru += [_r(x), _r(y), _r(th)]
        s = state.get(t)
        if s is not None:
            usr += [_r(s["usr"][0]), _r(s["usr"][1])]
            if s["feedback_mode"] == "arrow":
                has_arrow = True
                arrow += [_r(s["feedback"][0] * arrow_scale), _r(s["feedback"][1] * arrow_scale)]
            else:
                arrow += [0.0, 0.0]
        else:
            usr += usr[-2:] or [0.0, 0.0]
            arrow += [0.0, 0.0]
        c = cmd.get(t)
        f = c["force"] if c is not None else (0.0, 0.0)
        has_force = has_force or any(f)
        force += [_r(f[0]), _r(f[1])]
        cv = cov.get(t)
        lam.append(_sig(cv["lambda_min_info"]) if cv is not None else (lam[-1] if lam else 0.0))
    frame_dt = (t_s[1] - t_s[0]) if len(t_s) > 1 else 0.05

    # path keyframes (the /scene path strip, else /path), markers, switches, tiles
    path_t, path_pts = [], []
    markers: list[list[float]] = []
    sw_pos: list[list[float]] = []
    sw_t: list[float] = []
    sw_state: list[str] = []
    tiles_pos: list[list[float]] = []
    tile_size = 0.45
    for t, e in _entities(log):
        eid = e.get("id")
        if eid == "path" and e.get("lines"):
            pts = e["lines"][0]["points"]
            path_t.append(_r(t / 1e9, 4))
            path_pts.append([v for p in pts for v in (_r(p["x"]), _r(p["y"]))])
        elif eid == "markers" and not markers:
            markers = [[_r(s["pose"]["position"]["x"]), _r(s["pose"]["position"]["y"])] for s in e["spheres"]]
        elif eid == "switches" and e.get("cubes"):
            if not sw_pos:
                sw_pos = [[_r(c["pose"]["position"]["x"]), _r(c["pose"]["position"]["y"])] for c in e["cubes"]]
            st = "".join(_switch_state(c["color"]) for c in e["cubes"])
            if not sw_state or sw_state[-1] != st:
                sw_t.append(_r(t / 1e9, 4))
                sw_state.append(st)
        elif eid == "tiles" and e.get("cubes") and not tiles_pos:
            tiles_pos = [[_r(c["pose"]["position"]["x"]), _r(c["pose"]["position"]["y"])] for c in e["cubes"]]
            tile_size = float(e["cubes"][0]["size"]["x"])
    if not path_t:
        for t, p in log.messages.get(lf.TOPIC_PATH, []):
            path_t.append(_r(t / 1e9, 4))
            path_pts.append([_r(v) for xy in p["samples"] for v in xy])
    if not markers and protocol is not None:
        markers = [[_r(x), _r(y)] for x, y in protocol.controller.sensor.markers]

    events = []
    tiles_est: dict[int, float] = {}
    tiles_real: dict[int, float] = {}
    for t, e in log.messages.get(lf.TOPIC_TASK_EVENTS, []):
        ts = _r(t / 1e9, 4)
        if e["kind"] == "trial_started":
            continue
        if e["kind"] == "tile_visited":
            (tiles_est if e["by"] == "estimated" else tiles_real).setdefault(e["index"], ts)
        events.append([ts, e["kind"], e["index"], e["by"]])
    # [t, level, text, real_only]: a tile visit by the real robot was not shown to the participant
    log_lines = [[_r(t / 1e9, 4), p.get("level", 2), p.get("message", ""),
                  int(p.get("name") == "tile" and str(p.get("message", "")).endswith("by the real robot"))]
                 for t, p in log.messages.get(lf.TOPIC_EVENTS, [])]

    metrics, metrics_from = trial_metrics(log)
    rows = [[label, format_metric(k, metrics[k])] for k, label, _ in METRIC_ROWS if k in metrics]

    # world bounds: everything drawn, with a margin
    xs = est[0::3] + tru[0::3] + [p[0] for p in markers + sw_pos + tiles_pos]
    ys = est[1::3] + tru[1::3] + [p[1] for p in markers + sw_pos + tiles_pos]
    for pts in path_pts:
        xs += pts[0::2]
        ys += pts[1::2]
    if not xs:
        xs, ys = [-3.0, 3.0], [-3.0, 3.0]
    pad = 0.4
    bounds = [min(xs) - pad, max(xs) + pad, min(ys) - pad, max(ys) + pad]
    try:
        time_limit = float(md.get("time_limit_s", "nan"))
    except ValueError:
        time_limit = float("nan")
    duration = t_s[-1] if t_s else 0.0
    notice = ""
    if log.salvaged or not log.complete:
        notice = (f"This log is {status_line(log)}: the player shows it as far as it goes "
                  f"({duration:.2f} s of {time_limit:g} s).")
    return {
        "meta": {
            "file": log.path.name,
            "pseudonym": md.get("pseudonym", ""),
            "scenario": md.get("scenario", ""),
            "condition": condition,
            "seed": md.get("seed", ""),
            "attempt": md.get("attempt", ""),
            "operator": md.get("operator", ""),
            "software_version": md.get("software_version", ""),
            "counterfactual_of": md.get("counterfactual_of", ""),
            "status": status_line(log),
            "notes": list(log.notes),
            "notice": notice,
            "time_limit": time_limit if math.isfinite(time_limit) else duration,
            "duration": duration,
            "frame_dt": _r(frame_dt, 4),
            "stride": stride,
            "steps": n,
        },
        "bounds": [_r(b) for b in bounds],
        "frames": {"t": t_s, "est": est, "tru": tru, "usr": usr, "arrow": arrow if has_arrow else None,
                   "force": force if has_force else None, "lam": lam},
        "path": {"t": path_t, "pts": path_pts},
        "markers": markers,
        "switches": {"pos": sw_pos, "t": sw_t, "state": sw_state} if sw_pos else None,
        "tiles": {"pos": tiles_pos, "size": _r(tile_size), "est": [[i, t] for i, t in tiles_est.items()],
                  "real": [[i, t] for i, t in tiles_real.items()]} if tiles_pos else None,
        "events": events,
        "log": log_lines,
        "metrics": rows,
        "metrics_from": metrics_from,
    }


def _embed(data: dict) -> str:
    text = json.dumps(data, separators=(",", ":"), ensure_ascii=False, allow_nan=False)
    # nothing in the JSON may close the <script> element or open a comment
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def player_html(data: dict) -> str:
    m = data["meta"]
    title = f"navstudy replay — {m['pseudonym']} · {m['scenario']} · {m['condition']} · seed {m['seed']}"
    parts = {"TITLE": html.escape(title), "DATA": _embed(data), "SCRIPT": _SCRIPT.replace("@@TRAIL@@", repr(TRAIL_S))}
    return re.sub(r"@@(TITLE|DATA|SCRIPT)@@", lambda mo: parts[mo.group(1)], _TEMPLATE)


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


# --------------------------------------------------------------------------------------------------
# GIF
# --------------------------------------------------------------------------------------------------


def write_gif(source: Path | str | TrialLog, out: Path | str, *, frames: int = 150, fps: int = 10,
              real: bool = True, dpi: int = 72) -> Path:
    """Write a short animation (≤ ``GIF_MAX_FRAMES`` frames, evenly spaced over the trial) to ``out``.

    The participant's view (estimated robot, path, switches / tiles shown visited, controlled point,
    arrow) and, with ``real``, the true robot and its trail; λ_min(P⁻¹) under the scene with a cursor.
    """
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt
    from matplotlib.animation import PillowWriter
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Polygon, Rectangle

    log = source if isinstance(source, TrialLog) else load_trial(source)
    d = player_data(log, max_frames=4000)
    fr = d["frames"]
    T = fr["t"]
    if not T:
        raise UserError(f"{log.path}: no per-step messages to animate")
    out = Path(out)
    frames = max(1, min(int(frames), GIF_MAX_FRAMES, len(T)))
    picks = np.unique(np.linspace(0, len(T) - 1, frames).round().astype(int))
    est = np.asarray(fr["est"]).reshape(-1, 3)
    tru = np.asarray(fr["tru"]).reshape(-1, 3)
    usr = np.asarray(fr["usr"]).reshape(-1, 2)
    arrow = None if fr["arrow"] is None else np.asarray(fr["arrow"]).reshape(-1, 2)
    lam = np.asarray(fr["lam"])
    m = d["meta"]

    fig = plt.figure(figsize=(6, 7.4), dpi=dpi)
    ax = fig.add_axes((0.08, 0.30, 0.88, 0.64))
    axl = fig.add_axes((0.12, 0.06, 0.84, 0.17))
    x0, x1, y0, y1 = d["bounds"]
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.set_title(f"{m['pseudonym']} · {m['scenario']} · {m['condition']} · seed {m['seed']}", fontsize=9)
    if d["markers"]:
        mk = np.asarray(d["markers"])
        ax.scatter(mk[:, 0], mk[:, 1], s=30, c="k", zorder=3)
    tile_art = sw_art = None
    if d["tiles"]:
        tp = np.asarray(d["tiles"]["pos"])
        first = np.full(len(tp), np.inf)
        for i, t in d["tiles"]["est"]:
            first[i] = t
        h = d["tiles"]["size"] / 2
        tile_art = PatchCollection([Rectangle((x - h, y - h), 2 * h, 2 * h) for x, y in tp],
                                   facecolors=[(0.8, 0.8, 0.8, 0.6)] * len(tp), edgecolors="none", zorder=1)
        ax.add_collection(tile_art)
        real_first = np.full(len(tp), np.inf)
        for i, t in d["tiles"]["real"]:
            real_first[i] = t
        real_art = PatchCollection([Rectangle((x - 0.7 * h, y - 0.7 * h), 1.4 * h, 1.4 * h) for x, y in tp],
                                   facecolors="none", edgecolors=[(0.9, 0.5, 0.0, 0.0)] * len(tp), linewidths=1.2,
                                   zorder=2)
        ax.add_collection(real_art)
    if d["switches"]:
        sp = np.asarray(d["switches"]["pos"])
        sw_art = ax.scatter(sp[:, 0], sp[:, 1], s=120, marker="s", c="grey", zorder=2)
    (path_line,) = ax.plot([], [], color=(0.1, 0.3, 0.9), lw=1.5, zorder=4)
    (trail,) = ax.plot([], [], color=(0.9, 0.5, 0.0), lw=1, alpha=0.6, zorder=4)

    def tri(x, y, th, size=0.18):
        c, s = math.cos(th), math.sin(th)
        bx, by = x - 0.6 * size * c, y - 0.6 * size * s
        return [(x + size * c, y + size * s), (bx + 0.5 * size * s, by - 0.5 * size * c),
                (bx - 0.5 * size * s, by + 0.5 * size * c)]

    est_poly = Polygon(tri(0, 0, 0), closed=True, color=(0.1, 0.3, 0.9), zorder=6)
    tru_poly = Polygon(tri(0, 0, 0), closed=True, color=(0.9, 0.5, 0.0), alpha=0.8, zorder=5)
    ax.add_patch(est_poly)
    ax.add_patch(tru_poly)
    (usr_pt,) = ax.plot([], [], "o", color=(0.1, 0.7, 0.2), ms=6, zorder=7)
    quiv = ax.quiver([0], [0], [0], [0], color=(0.1, 0.7, 0.2), angles="xy", scale_units="xy", scale=1,
                     width=0.006, zorder=7) if arrow is not None else None
    clock = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize=9)
    ax.text(0.02, 0.015, "blue: estimated robot and path (shown) · green: controlled point"
            + (" · orange: true robot (not shown)" if real else ""), transform=ax.transAxes, fontsize=7)
    axl.plot(T, lam, color=(0.1, 0.3, 0.9), lw=1)
    for t, kind, _i, _by in d["events"]:
        if kind == "switch_activated":
            axl.axvline(t, color=(0.1, 0.7, 0.2), lw=1)
        elif kind in ("operator_ended", "time_limit"):
            axl.axvline(t, color="k", lw=1)
    axl.set_xlim(0, max(m["time_limit"], T[-1]))
    axl.set_ylabel("λ_min(P⁻¹)", fontsize=8)
    axl.set_xlabel("time [s]", fontsize=8)
    axl.tick_params(labelsize=7)
    cursor = axl.axvline(0, color=(0.85, 0.1, 0.1), lw=1)
    pk, pp = d["path"]["t"], d["path"]["pts"]
    sk, ss = (d["switches"]["t"], d["switches"]["state"]) if d["switches"] else ([], [])
    colours = {"0": (0.5, 0.5, 0.5), "1": (0.85, 0.1, 0.1), "2": (0.1, 0.7, 0.2)}
    writer = PillowWriter(fps=fps)
    try:
        with writer.saving(fig, str(out), dpi):
            for k in picks:
                t = T[k]
                j = bisect_right(pk, t) - 1
                if j >= 0:
                    pts = np.asarray(pp[j]).reshape(-1, 2)
                    pts = np.vstack([pts, pts[:1]])
                    path_line.set_data(pts[:, 0], pts[:, 1])
                est_poly.set_xy(tri(*est[k]))
                usr_pt.set_data([usr[k, 0]], [usr[k, 1]])
                if quiv is not None:
                    quiv.set_offsets([usr[k]])
                    quiv.set_UVC([arrow[k, 0]], [arrow[k, 1]])
                if real:
                    tru_poly.set_xy(tri(*tru[k]))
                    k0 = max(0, bisect_right(T, t - TRAIL_S) - 1)
                    trail.set_data(tru[k0: k + 1, 0], tru[k0: k + 1, 1])
                tru_poly.set_visible(real)
                if tile_art is not None:
                    shown = first <= t
                    tile_art.set_facecolors([(0.85, 0.1, 0.1, 1.0) if v else (0.8, 0.8, 0.8, 0.6) for v in shown])
                    real_art.set_edgecolors([(0.9, 0.5, 0.0, 1.0 if v and real else 0.0) for v in real_first <= t])
                if sw_art is not None:
                    js = bisect_right(sk, t) - 1
                    if js >= 0:
                        sw_art.set_facecolors([colours[c] for c in ss[js]])
                clock.set_text(f"t = {t:.1f} s / {m['time_limit']:g} s")
                cursor.set_xdata([t, t])
                writer.grab_frame()
    except OSError as e:
        raise UserError(f"cannot write {out}: {e.strerror or e}") from None
    finally:
        plt.close(fig)
    return out


# --------------------------------------------------------------------------------------------------
# The HTML template and the player script (self-contained: no external src or href)
# --------------------------------------------------------------------------------------------------

_TEMPLATE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>@@TITLE@@</title>
<style>
body { font: 14px/1.35 system-ui, -apple-system, "Segoe UI", sans-serif; margin: 12px 16px; color: #222; }
h1 { font-size: 17px; margin: 0 0 4px 0; }
#sub { color: #555; margin-bottom: 6px; }
#notice { background: #fff3cd; border: 1px solid #e0c060; padding: 6px 10px; margin: 6px 0; display: none; }
#errors { color: #b00; white-space: pre-wrap; }
#main { display: flex; gap: 14px; align-items: flex-start; }
#scene { border: 1px solid #ccc; background: #fff; width: 640px; height: 640px; }
#side { width: 400px; }
#side h2 { font-size: 14px; margin: 8px 0 4px 0; }
table { border-collapse: collapse; }
td { padding: 1px 8px 1px 0; vertical-align: top; }
td.v { text-align: right; font-variant-numeric: tabular-nums; }
#controls { display: flex; gap: 10px; align-items: center; margin: 8px 0 4px 0; flex-wrap: wrap; }
#scrub { width: 520px; }
#clock { font-variant-numeric: tabular-nums; min-width: 150px; display: inline-block; }
#plot { border: 1px solid #ccc; width: 1056px; height: 170px; cursor: crosshair; background: #fff; }
#loglines { font: 12px/1.3 ui-monospace, monospace; max-height: 190px; overflow-y: auto; background: #fafafa;
  border: 1px solid #ddd; padding: 4px; }
.key { display: inline-block; width: 12px; height: 12px; vertical-align: -1px; margin-right: 4px; }
.legend div { margin: 1px 0; }
.small { color: #666; font-size: 12px; }
button { min-width: 84px; }
</style>
</head>
<body>
<h1 id="title">@@TITLE@@</h1>
<div id="sub"></div>
<div id="notice"></div>
<div id="errors"></div>
<div id="controls">
  <button id="play" type="button" title="play / pause (space)">&#9654; Play</button>
  <label>speed <select id="speed">
    <option value="0.25">0.25&times;</option><option value="0.5">0.5&times;</option>
    <option value="1" selected>1&times;</option><option value="2">2&times;</option>
    <option value="4">4&times;</option><option value="8">8&times;</option><option value="16">16&times;</option>
  </select></label>
  <input id="scrub" type="range" min="0" max="1" step="0.05" value="0" aria-label="time">
  <span id="clock"></span>
  <label title="overlay the true robot, its trail and the real visits"><input id="real" type="checkbox">
    show what really happened</label>
</div>
<div id="main">
  <canvas id="scene" width="640" height="640"></canvas>
  <div id="side">
    <div class="legend" id="legend"></div>
    <h2>Trial metrics</h2>
    <div class="small" id="metricsfrom"></div>
    <table id="metrics"></table>
    <h2>Events</h2>
    <div class="small">tile visits by the real robot only with "show what really happened"</div>
    <div id="loglines"></div>
  </div>
</div>
<canvas id="plot" width="1056" height="170"></canvas>
<div class="small">λ<sub>min</sub>(P<sup>-1</sup>) over time; click or drag to seek.
  Ticks: green = switch activated, red = tile shown visited (estimated robot), orange = tile really visited
  (when shown), black = end. Keys: space play/pause, &larr;/&rarr; step.</div>
<script type="application/json" id="trial-data">@@DATA@@</script>
<script>
@@SCRIPT@@
</script>
</body>
</html>
"""

_SCRIPT = r"""
"use strict";
(function () {
const errBox = document.getElementById("errors");
window.addEventListener("error", function (e) { errBox.textContent += "error: " + e.message + "\n"; });
const D = JSON.parse(document.getElementById("trial-data").textContent);
const M = D.meta, F = D.frames, T = F.t, N = T.length;
const BLUE = "rgb(26,77,230)", ORANGE = "rgb(230,128,0)", GREEN = "rgb(26,179,51)", RED = "rgb(217,26,26)";
const GREY = "rgb(128,128,128)";
const $ = (id) => document.getElementById(id);
const scene = $("scene"), plot = $("plot"), scrub = $("scrub"), playBtn = $("play");
const speedSel = $("speed"), realBox = $("real"), clock = $("clock");
const tEnd = N ? T[N - 1] : 0, TRAIL = @@TRAIL@@, FORCE_M_PER_N = 2;
let cur = N ? T[0] : 0, playing = false, lastWall = null;

$("sub").textContent = "file " + M.file + " · operator " + M.operator + " · attempt " + M.attempt +
  " · navstudy " + M.software_version + " · " + M.status + " · " + M.steps + " steps" +
  (M.stride > 1 ? " (shown every " + M.stride + " steps)" : "") +
  (M.counterfactual_of ? " · COUNTERFACTUAL (open-loop re-use of another trial's input)" : "");
if (M.notice) { const n = $("notice"); n.textContent = M.notice; n.style.display = "block"; }
scrub.min = N ? T[0] : 0; scrub.max = tEnd; scrub.step = M.frame_dt || 0.05; scrub.value = cur;

// metrics table and legend
const mt = $("metrics");
for (const [k, v] of D.metrics) {
  const tr = document.createElement("tr");
  const a = document.createElement("td"); a.textContent = k;
  const b = document.createElement("td"); b.className = "v"; b.textContent = v;
  tr.appendChild(a); tr.appendChild(b); mt.appendChild(tr);
}
$("metricsfrom").textContent = (M.notice ? "as far as the log goes, " : "whole trial, ") + D.metrics_from;
function key(col, text, border) {
  const d = document.createElement("div");
  const s = document.createElement("span"); s.className = "key";
  if (border) { s.style.border = "2px solid " + col; } else { s.style.background = col; }
  d.appendChild(s); d.appendChild(document.createTextNode(text)); $("legend").appendChild(d);
}
key(BLUE, "estimated robot and path (what the participant saw)");
key(GREEN, "controlled point");
if (F.arrow) key("rgb(0,120,30)", "feedback arrow on the screen (CG-V)");
if (F.force) key("rgb(140,60,200)", "force on the hand (CG-H), " + FORCE_M_PER_N + " m per N: felt, not seen (dashed)");
if (D.switches) { key(RED, "next switch"); key(GREEN, "activated switch"); key(GREY, "switch"); }
if (D.tiles) { key(RED, "tile shown visited (by the estimated robot)"); key(ORANGE, "tile really visited", true); }
key(ORANGE, "true robot and its trail, the last " + TRAIL + " s strong (toggle: show what really happened)");

// lookups
function floorIndex(arr, t) {  // largest i with arr[i] <= t, or -1
  let lo = 0, hi = arr.length - 1, ans = -1;
  while (lo <= hi) { const mid = (lo + hi) >> 1; if (arr[mid] <= t) { ans = mid; lo = mid + 1; } else hi = mid - 1; }
  return ans;
}
const tileEst = D.tiles ? new Array(D.tiles.pos.length).fill(Infinity) : null;
const tileReal = D.tiles ? new Array(D.tiles.pos.length).fill(Infinity) : null;
if (D.tiles) { for (const [i, t] of D.tiles.est) tileEst[i] = t; for (const [i, t] of D.tiles.real) tileReal[i] = t; }

// world -> canvas
function fit(cv) {
  const dpr = window.devicePixelRatio || 1, r = cv.getBoundingClientRect();
  const w = Math.max(1, Math.round(r.width * dpr)), h = Math.max(1, Math.round(r.height * dpr));
  if (cv.width !== w || cv.height !== h) { cv.width = w; cv.height = h; }
  return dpr;
}
const [bx0, bx1, by0, by1] = D.bounds;
let S = 1, ox = 0, oy = 0, px = 1;
function setView() {
  px = fit(scene);
  S = Math.min(scene.width / (bx1 - bx0), scene.height / (by1 - by0));
  ox = (scene.width - S * (bx1 - bx0)) / 2; oy = (scene.height - S * (by1 - by0)) / 2;
}
const X = (x) => ox + (x - bx0) * S, Y = (y) => scene.height - oy - (y - by0) * S;

function seg(g, x0, y0, x1, y1) { g.beginPath(); g.moveTo(x0, y0); g.lineTo(x1, y1); g.stroke(); }
function poly(g, n, xy, closed) {  // xy(i) -> [x, y] in canvas pixels
  g.beginPath();
  for (let i = 0; i < n; i++) { const [x, y] = xy(i); if (i) g.lineTo(x, y); else g.moveTo(x, y); }
  if (closed) g.closePath();
  g.stroke();
}
function robot(g, x, y, th, col, alpha) {
  const L = 0.22;
  const c = Math.cos(th), s = Math.sin(th);
  g.globalAlpha = alpha; g.fillStyle = col; g.beginPath();
  g.moveTo(X(x + L * c), Y(y + L * s));
  g.lineTo(X(x - 0.6 * L * c - 0.5 * L * s), Y(y - 0.6 * L * s + 0.5 * L * c));
  g.lineTo(X(x - 0.6 * L * c + 0.5 * L * s), Y(y - 0.6 * L * s - 0.5 * L * c));
  g.closePath(); g.fill(); g.globalAlpha = 1;
}
function arrowTo(g, x, y, dx, dy, col, dashed) {
  const len = Math.hypot(dx, dy); if (len < 1e-6) return;
  const ux = dx / len, uy = dy / len, hl = Math.min(0.3 * len, 0.1), hw = 0.04;
  g.strokeStyle = col; g.fillStyle = col; g.lineWidth = 2.5 * px;
  if (dashed) g.setLineDash([5 * px, 4 * px]);
  g.beginPath(); g.moveTo(X(x), Y(y)); g.lineTo(X(x + dx - hl * ux), Y(y + dy - hl * uy)); g.stroke();
  g.setLineDash([]);
  g.beginPath(); g.moveTo(X(x + dx), Y(y + dy));
  g.lineTo(X(x + dx - hl * ux - hw * uy), Y(y + dy - hl * uy + hw * ux));
  g.lineTo(X(x + dx - hl * ux + hw * uy), Y(y + dy - hl * uy - hw * ux)); g.closePath(); g.fill();
}

function drawScene(t) {
  setView();
  const g = scene.getContext("2d"), real = realBox.checked;
  g.clearRect(0, 0, scene.width, scene.height);
  // grid every 0.5 m
  g.strokeStyle = "#eee"; g.lineWidth = 1;
  for (let x = Math.ceil(bx0 * 2) / 2; x <= bx1; x += 0.5) seg(g, X(x), Y(by0), X(x), Y(by1));
  for (let y = Math.ceil(by0 * 2) / 2; y <= by1; y += 0.5) seg(g, X(bx0), Y(y), X(bx1), Y(y));
  g.strokeStyle = "#ccc"; g.beginPath(); g.moveTo(X(0), Y(by0)); g.lineTo(X(0), Y(by1));
  g.moveTo(X(bx0), Y(0)); g.lineTo(X(bx1), Y(0)); g.stroke();
  const k = Math.max(0, floorIndex(T, t));
  // tiles
  if (D.tiles) {
    const h = D.tiles.size / 2;
    D.tiles.pos.forEach(([x, y], i) => {
      g.fillStyle = tileEst[i] <= t ? "rgba(217,26,26,0.85)" : "rgba(204,204,204,0.6)";
      g.fillRect(X(x - h), Y(y + h), 2 * h * S, 2 * h * S);
      if (real && tileReal[i] <= t) {
        g.strokeStyle = ORANGE; g.lineWidth = 2.5 * px;
        g.strokeRect(X(x - 0.7 * h), Y(y + 0.7 * h), 1.4 * h * S, 1.4 * h * S);
      }
    });
  }
  // markers
  g.fillStyle = "#000";
  for (const [x, y] of D.markers) { g.beginPath(); g.arc(X(x), Y(y), 0.06 * S, 0, 2 * Math.PI); g.fill(); }
  // switches as displayed
  if (D.switches) {
    const j = floorIndex(D.switches.t, t), st = j >= 0 ? D.switches.state[j] : D.switches.state[0];
    D.switches.pos.forEach(([x, y], i) => {
      g.fillStyle = st[i] === "2" ? GREEN : (st[i] === "1" ? RED : GREY);
      g.fillRect(X(x - 0.15), Y(y + 0.15), 0.3 * S, 0.3 * S);
      g.fillStyle = "#fff"; g.font = (11 * px) + "px sans-serif"; g.textAlign = "center"; g.textBaseline = "middle";
      g.fillText(String(i), X(x), Y(y));  // the index the events name (0-based)
    });
  }
  // path (interpolated between keyframes of the same size)
  const P = D.path;
  if (P.t.length) {
    let j = floorIndex(P.t, t); if (j < 0) j = 0;
    let pts = P.pts[j];
    if (j + 1 < P.t.length && P.pts[j + 1].length === pts.length && P.t[j + 1] > P.t[j]) {
      const a = Math.min(1, Math.max(0, (t - P.t[j]) / (P.t[j + 1] - P.t[j]))), q = P.pts[j + 1];
      pts = pts.map((v, i) => v + a * (q[i] - v));
    }
    g.strokeStyle = BLUE; g.lineWidth = 2 * px;
    poly(g, pts.length / 2, (i) => [X(pts[2 * i]), Y(pts[2 * i + 1])], true);
  }
  if (!N) return;
  // what really happened
  if (real) {
    const k0 = Math.max(0, floorIndex(T, t - TRAIL));
    g.strokeStyle = "rgba(230,128,0,0.18)"; g.lineWidth = 1 * px;
    poly(g, k0 + 1, (i) => [X(F.tru[3 * i]), Y(F.tru[3 * i + 1])], false);
    g.strokeStyle = "rgba(230,128,0,0.7)"; g.lineWidth = 1.5 * px;
    poly(g, k - k0 + 1, (i) => [X(F.tru[3 * (k0 + i)]), Y(F.tru[3 * (k0 + i) + 1])], false);
    robot(g, F.tru[3 * k], F.tru[3 * k + 1], F.tru[3 * k + 2], ORANGE, 0.85);
  }
  robot(g, F.est[3 * k], F.est[3 * k + 1], F.est[3 * k + 2], BLUE, 1);
  const ux = F.usr[2 * k], uy = F.usr[2 * k + 1];
  g.fillStyle = GREEN; g.beginPath(); g.arc(X(ux), Y(uy), 0.05 * S, 0, 2 * Math.PI); g.fill();
  if (F.arrow) arrowTo(g, ux, uy, F.arrow[2 * k], F.arrow[2 * k + 1], "rgb(0,120,30)", false);
  if (F.force) arrowTo(g, ux, uy, FORCE_M_PER_N * F.force[2 * k], FORCE_M_PER_N * F.force[2 * k + 1],
                       "rgb(140,60,200)", true);
  // heads-up text
  g.fillStyle = "#222"; g.font = (13 * px) + "px sans-serif"; g.textAlign = "left"; g.textBaseline = "top";
  const lines = ["t = " + t.toFixed(2) + " s / " + M.time_limit + " s   (" + M.condition + ")"];
  if (D.tiles) {
    const shown = tileEst.filter((v) => v <= t).length, really = tileReal.filter((v) => v <= t).length;
    lines.push("tiles shown visited: " + shown + (real ? "   really visited: " + really : ""));
  }
  if (D.switches) {
    const j = floorIndex(D.switches.t, t), st = j >= 0 ? D.switches.state[j] : D.switches.state[0];
    lines.push("switches activated: " + st.split("").filter((c) => c === "2").length + " / " + st.length);
  }
  if (real) {
    const e = Math.hypot(F.tru[3 * k] - F.est[3 * k], F.tru[3 * k + 1] - F.est[3 * k + 1]);
    lines.push("estimation error: " + e.toFixed(3) + " m");
  }
  lines.forEach((s, i) => g.fillText(s, 8 * px, (6 + 17 * i) * px));
}

// λ plot and time line
const lamMax = N ? Math.max.apply(null, F.lam) * 1.08 || 1 : 1;
const tMax = Math.max(M.time_limit || 0, tEnd) || 1;
const PL = 58, PR = 12, PT = 8, PB = 22;
const fmtTick = (v) => (v >= 1000 ? (v / 1000).toFixed(2) + "k" : (v >= 10 ? v.toFixed(0) : v.toPrecision(2)));
function drawPlot(t) {
  const dpr = fit(plot), g = plot.getContext("2d"), W = plot.width, H = plot.height, real = realBox.checked;
  const l = PL * dpr, r = W - PR * dpr, top = PT * dpr, bot = H - PB * dpr;
  const TX = (s) => l + (s / tMax) * (r - l), LY = (v) => bot - (v / lamMax) * (bot - top);
  g.clearRect(0, 0, W, H);
  g.font = (11 * dpr) + "px sans-serif"; g.fillStyle = "#444"; g.strokeStyle = "#ddd"; g.lineWidth = 1;
  const stepT = tMax > 200 ? 50 : (tMax > 60 ? 10 : (tMax > 20 ? 5 : 1));
  g.textAlign = "center"; g.textBaseline = "top";
  for (let s = 0; s <= tMax + 1e-9; s += stepT) {
    seg(g, TX(s), top, TX(s), bot); g.fillText(s + " s", TX(s), bot + 4 * dpr);
  }
  g.textAlign = "right"; g.textBaseline = "middle";
  for (let i = 0; i <= 4; i++) {
    const v = lamMax * i / 4;
    seg(g, l, LY(v), r, LY(v)); g.fillText(fmtTick(v), l - 4 * dpr, LY(v));
  }
  g.save(); g.translate(12 * dpr, (top + bot) / 2); g.rotate(-Math.PI / 2); g.textAlign = "center";
  g.fillText("λmin(P⁻¹)", 0, 0); g.restore();
  // events
  for (const [s, kind, , by] of D.events) {
    const x = TX(s);
    if (kind === "switch_activated") { g.strokeStyle = GREEN; g.lineWidth = 2 * dpr; seg(g, x, top, x, bot); }
    else if (kind === "tile_visited") {
      g.lineWidth = 1;
      if (by === "estimated") { g.strokeStyle = RED; seg(g, x, top, x, top + 10 * dpr); }
      else if (real) { g.strokeStyle = ORANGE; seg(g, x, bot - 10 * dpr, x, bot); }
    } else { g.strokeStyle = "#000"; g.lineWidth = 2 * dpr; seg(g, x, top, x, bot); }
  }
  // λ
  g.strokeStyle = BLUE; g.lineWidth = 1.3 * dpr;
  poly(g, N, (i) => [TX(T[i]), LY(F.lam[i])], false);
  // cursor
  g.strokeStyle = RED; g.lineWidth = 1.5 * dpr; g.beginPath(); g.moveTo(TX(t), top); g.lineTo(TX(t), bot); g.stroke();
  const k = Math.max(0, floorIndex(T, t));
  if (N) {
    g.fillStyle = RED; g.textAlign = "left"; g.textBaseline = "top";
    g.fillText("λ = " + F.lam[k].toPrecision(4), Math.min(TX(t) + 4 * dpr, r - 80 * dpr), top + 13 * dpr);
  }
}

const logBox = $("loglines");
let logShown = -2;
const logT = D.log.map((x) => x[0]);
let logReal = null;
function drawLog(t) {
  const j = floorIndex(logT, t), real = realBox.checked;
  if (j === logShown && real === logReal) return;
  logShown = j; logReal = real; logBox.textContent = "";
  for (let i = j; i >= 0; i--) {
    if (D.log[i][3] && !real) continue;  // not shown to the participant
    const d = document.createElement("div");
    d.textContent = D.log[i][0].toFixed(2) + " s  " + D.log[i][2];
    if (i === j) d.style.fontWeight = "bold";
    logBox.appendChild(d);
  }
}

function render() {
  clock.textContent = cur.toFixed(2) + " / " + tEnd.toFixed(2) + " s";
  scrub.value = cur;
  drawScene(cur); drawPlot(cur); drawLog(cur);
}
function seek(t) { cur = Math.min(tEnd, Math.max(N ? T[0] : 0, t)); render(); }
function setPlaying(p) {
  playing = p && N > 0; lastWall = null;
  playBtn.innerHTML = playing ? "&#10074;&#10074; Pause" : "&#9654; Play";
  if (playing) { if (cur >= tEnd) cur = T[0]; requestAnimationFrame(tick); }
}
function tick(now) {
  if (!playing) return;
  if (lastWall !== null) { cur += (now - lastWall) / 1000 * parseFloat(speedSel.value); }
  lastWall = now;
  if (cur >= tEnd) { cur = tEnd; render(); setPlaying(false); return; }
  render(); requestAnimationFrame(tick);
}
playBtn.addEventListener("click", () => setPlaying(!playing));
scrub.addEventListener("input", () => seek(parseFloat(scrub.value)));
realBox.addEventListener("change", render);
window.addEventListener("resize", render);
let dragging = false;
function plotSeek(e) {
  const rc = plot.getBoundingClientRect(), x = e.clientX - rc.left;
  seek((x - PL) / (rc.width - PL - PR) * tMax);
}
plot.addEventListener("mousedown", (e) => { dragging = true; plotSeek(e); });
window.addEventListener("mousemove", (e) => { if (dragging) plotSeek(e); });
window.addEventListener("mouseup", () => { dragging = false; });
window.addEventListener("keydown", (e) => {
  if (e.target && e.target.tagName === "SELECT") return;
  if (e.code === "Space") { e.preventDefault(); setPlaying(!playing); }
  else if (e.code === "ArrowRight") seek(cur + (M.frame_dt || 0.05) * (e.shiftKey ? 20 : 1));
  else if (e.code === "ArrowLeft") seek(cur - (M.frame_dt || 0.05) * (e.shiftKey ? 20 : 1));
});
// #t=SECONDS&real=1
const h = new URLSearchParams(location.hash.replace(/^#/, ""));
if (h.has("t")) cur = Math.min(tEnd, Math.max(0, parseFloat(h.get("t")) || 0));
if (h.get("real") === "1") realBox.checked = true;
render();
document.body.dataset.ready = "1";
document.body.dataset.frames = String(N);
})();
"""
