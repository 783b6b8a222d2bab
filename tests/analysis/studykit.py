"""A synthetic study data folder for the report tests: MCAP trial files written with TrialWriter after the
log contract, a registry with plans, completed attempts and questionnaires — and the known metrics.

Every trial is a short run at 20 Hz. The robot drives a circle whose centre drifts across the floor;
the estimate is the true position plus an offset of known length (condition- and participant-dependent);
λ_min(P⁻¹) per step is known (P = R diag(1/λ, 2/λ, 4/λ) Rᵀ); u_h has a known constant norm. Switch
events (#1) and tile visits (#2, from the geometry of both trajectories on the protocol's 10 × 10 grid)
are derived from the positions. ``expected`` holds the metrics computed here, loop by loop, independently
of analysis.report.trial_table.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from experiment.log import format as lf
from experiment.log.writer import TrialWriter
from participants.registry import QuestionnaireAnswers, Registry
from participants.study import load_study

REPO = Path(__file__).resolve().parents[2]
STUDY_FILE = REPO / "protocols" / "study.toml"
STEP_NS = 50_000_000  # 20 Hz
CONDITIONS = ("N", "CG-N", "CG-V", "CG-H")
SWITCHES = ((1.5, 1.5), (-1.5, 1.5), (-1.5, -1.5), (1.5, -1.5))

PROTOCOLS = {
    "power_grid": (
        '[scenario]\nname = "power_grid"\ntime_limit_s = {limit}\n\n'
        "[power_grid]\nswitch_positions = [[1.5, 1.5], [-1.5, 1.5], [-1.5, -1.5], [1.5, -1.5]]\n"
        "activation_radius = 0.15\n"
    ),
    "infrastructure_monitoring": (
        '[scenario]\nname = "infrastructure_monitoring"\ntime_limit_s = {limit}\n\n'
        "[monitoring]\nnx = 10\nny = 10\nx_range = [-2.25, 2.25]\ny_range = [-2.25, 2.25]\nvisit_radius = 0.2\n"
    ),
}
TILES = np.column_stack([g.ravel() for g in np.meshgrid(np.linspace(-2.25, 2.25, 10), np.linspace(-2.25, 2.25, 10))])

#: Condition effects: mean λ, estimation offset (m), switches done in #1 (4 = completed), operator ends #2.
LAMBDA = {"N": 0.8, "CG-N": 1.2, "CG-V": 1.9, "CG-H": 2.3}
OFFSET = {"N": 0.45, "CG-N": 0.25, "CG-V": 0.12, "CG-H": 0.08}
RATING = {
    "power_grid": {"N": 3, "CG-N": 4, "CG-V": 7, "CG-H": 8},
    "infrastructure_monitoring": {"N": 5, "CG-N": 5, "CG-V": 6, "CG-H": 7},
}


@dataclass
class Study:
    data: Path
    expected: pd.DataFrame  # one row per written complete trial: participant, scenario, condition, file, metrics
    participants: list[str]


def metadata(pseudonym: str, scenario: str, condition: str, attempt: int, limit: float, **over) -> dict[str, str]:
    md = lf.trial_metadata(
        pseudonym=pseudonym,
        scenario=scenario,
        condition=condition,
        seed=1234,
        attempt=attempt,
        operator="simulated:kit",
        protocol_toml=PROTOCOLS[scenario].format(limit=limit),
        software_version="0.1.0",
        time_limit_s=limit,
        wall_clock_start="2024-05-01T09:30:00.000000Z",
    )
    md.update(over)
    return md


def trial_signals(pi: int, scenario: str, condition: str, seconds: float, rng: np.random.Generator) -> dict:
    """The per-step signals of one trial and its events (times in ns)."""
    n = int(round(seconds * 1e9 / STEP_NS)) + 1
    t = np.arange(n) * STEP_NS
    ts = t / 1e9
    ci = CONDITIONS.index(condition)
    # the loop's centre sweeps the floor (a slow lawnmower), the robot circles it (radius 1.2 m)
    phase = 2 * math.pi * ts / 4.0 + pi
    cx = -1.5 + 3.0 * (ts / max(seconds, 1e-9))
    cy = 0.9 * np.sin(2 * math.pi * ts / max(seconds, 1e-9) + 0.3 * pi)
    truth = np.column_stack([cx + 1.2 * np.cos(phase), cy + 1.2 * np.sin(phase)])
    off = OFFSET[condition] * (1 + 0.15 * pi)
    ang = 0.7 * ts + ci
    est = truth + off * np.column_stack([np.cos(ang), np.sin(ang)])
    lam = LAMBDA[condition] * (1 + 0.1 * pi) * (1 + 0.3 * np.sin(ts * (1 + ci))) + 0.01 * rng.random(n)
    u_norm = 0.1 + 0.02 * ci + 0.01 * pi
    events: list[tuple[int, dict]] = []
    end = n - 1
    jitter = 0.04 * rng.random()
    completed = False
    if scenario == "power_grid":
        n_done = 4 if condition != "N" or pi % 2 == 0 else 3
        completed = n_done == 4
        k_sw = [int((j + 1) * (n - 1) / (4 + (condition == "N")) * (1 - 0.05 * ci - jitter)) for j in range(n_done)]
        for j, k in enumerate(k_sw):
            x, y = SWITCHES[j]
            events.append((t[k], lf.task_event("switch_activated", j, "real", x, y)))
        if n_done == 4:
            end = k_sw[-1]
    else:
        if condition != "N":
            completed = True
            end = int((n - 1) * (0.8 + 0.04 * ci - 0.02 * pi - jitter))
            events.append((t[end], lf.task_event("operator_ended", -1, "operator", *truth[end])))
    # tiles from the geometry (on the trajectory up to the end)
    if scenario == "infrastructure_monitoring":
        for who, xy in (("real", truth), ("estimated", est)):
            seen: set[int] = set()
            for k in range(end + 1):
                d = np.hypot(*(TILES - xy[k]).T)
                for j in np.flatnonzero(d < 0.2):
                    if j not in seen:
                        seen.add(int(j))
                        events.append((t[k], lf.task_event("tile_visited", int(j), who, *TILES[j])))
    events.sort(key=lambda e: e[0])
    return {
        "n": end + 1,
        "t": t[: end + 1],
        "truth": truth[: end + 1],
        "est": est[: end + 1],
        "lam": lam[: end + 1],
        "u_norm": u_norm,
        "events": events,
        "completed": completed,
        "end_ns": int(t[end]),
    }


def expected_metrics(sig: dict, scenario: str, limit: float) -> dict:
    """The metrics of one trial, computed plainly (loops)."""
    n = sig["n"]
    kinds = [(e["kind"], e["index"], e["by"]) for _, e in sig["events"]]
    completed = bool(sig["completed"])
    ctime = sig["end_ns"] / 1e9 if completed else limit
    err = sum(math.dist(sig["truth"][k], sig["est"][k]) for k in range(n)) / n
    length = sum(math.dist(sig["truth"][k], sig["truth"][k + 1]) for k in range(n - 1))
    out = {
        "completed": completed,
        "completion_time_s": ctime,
        "completion_time_normalized": ctime / limit,
        "lambda_min_info_mean": float(sum(sig["lam"]) / n),
        "estimation_error_mean_m": err,
        "path_length_m": length,
        "operator_effort": sig["u_norm"] * STEP_NS / 1e9 * n,
        "switches_activated": math.nan,
        "tiles_real": math.nan,
        "tiles_estimated": math.nan,
        "tile_difference": math.nan,
    }
    if scenario == "power_grid":
        out["switches_activated"] = float(len({i for k, i, _ in kinds if k == "switch_activated"}))
    else:
        real = len({i for k, i, b in kinds if k == "tile_visited" and b == "real"})
        est = len({i for k, i, b in kinds if k == "tile_visited" and b == "estimated"})
        out.update(tiles_real=float(real), tiles_estimated=float(est), tile_difference=float(est - real))
    return out


def outcome_of(exp: dict, limit: float) -> dict:
    def count(key: str) -> int:
        return 0 if math.isnan(exp[key]) else int(exp[key])

    return {
        "completed": exp["completed"],
        "completion_time_s": exp["completion_time_s"],
        "time_limit_s": limit,
        "completion_time_normalized": exp["completion_time_normalized"],
        "lambda_min_info_mean": exp["lambda_min_info_mean"],
        "switches_activated": count("switches_activated"),
        "tiles_real": count("tiles_real"),
        "tiles_estimated": count("tiles_estimated"),
        "tile_difference": count("tile_difference"),
        "estimation_error_mean_m": exp["estimation_error_mean_m"],
        "path_length_m": exp["path_length_m"],
        "operator_effort": exp["operator_effort"],
        "ended_by": "completed" if exp["completed"] else "time_limit",
    }


def write_trial(path: Path, md: dict, sig: dict, outcome: dict | None, *, scene: bool = False) -> Path:
    """One trial file after the contract (fsync off: test data)."""
    rng = np.random.default_rng(7)
    ev = list(sig["events"])
    with TrialWriter(path, md, fsync=False) as w:
        w.write(lf.TOPIC_TASK_EVENTS, 0, lf.task_event("trial_started"))
        for k in range(sig["n"]):
            t = int(sig["t"][k])
            x, y = sig["truth"][k]
            ex, ey = sig["est"][k]
            w.write(lf.TOPIC_TRUTH_POSE, t, lf.pose_in_frame(t, x, y, 0.1 * k))
            w.write(lf.TOPIC_ESTIMATE_POSE, t, lf.pose_in_frame(t, ex, ey, 0.1 * k))
            lam = float(sig["lam"][k])
            a = 0.3 * k
            R = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
            P = R @ np.diag([1 / lam, 0.5 / lam, 0.25 / lam]) @ R.T
            w.write(lf.TOPIC_COVARIANCE, t, lf.covariance(P, lam))
            ang = 0.05 * k
            u = sig["u_norm"] * np.array([math.cos(ang), math.sin(ang)])
            ended = md["scenario"] != "power_grid" and sig["completed"] and k == sig["n"] - 1
            w.write(lf.TOPIC_OPERATOR_COMMAND, t, lf.operator_command(u, "simulated:kit", ended=ended))
            w.write(
                lf.TOPIC_CONTROLLER_STATE,
                t,
                lf.controller_state(
                    s=t / 1e9,
                    usr=[x, y],
                    usr_desired=[x, y],
                    feedback=rng.normal(size=2),
                    feedback_mode="none",
                    schatten_norm=1.0,
                    v=0.5,
                    omega=0.1,
                    loop_length=10.0,
                ),
            )
            if scene and k % 20 == 0:
                ents = [
                    lf.scene_entity(t, f"tile{i}", cubes=[lf.cube(*TILES[i], (0.4, 0.4, 0.01), lf.color(1, 0, 0))])
                    for i in range(100)
                ]
                w.write(lf.TOPIC_SCENE, t, lf.scene_update(t, *ents))
            while ev and ev[0][0] <= t:
                te, payload = ev.pop(0)
                w.write(lf.TOPIC_TASK_EVENTS, t, payload)
        if outcome is not None:
            w.write(lf.TOPIC_OUTCOME, int(sig["t"][-1]), outcome)
    return path


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def make_study(
    root: Path,
    *,
    n_participants: int = 5,
    seconds: float = 3.0,
    limits: dict[str, float] | None = None,
    simulated: bool = True,
    questionnaires: bool = True,
    tamper: tuple[str, str, str] | None = None,
    scene: bool = False,
    operator: str = "simulated:kit",
) -> Study:
    """A data folder under ``root`` with ``n_participants`` × 2 scenarios × 4 conditions of complete trials.

    ``limits``: time limit per scenario (default: ``seconds`` for both, so that a trial that does not
    finish runs to its limit). ``tamper``: (participant, scenario, condition) whose /trial/outcome gets a
    wrong lambda_min_info_mean and tiles/switch count. ``scene``: also write /scene (100 tiles, 1 Hz) as
    the trial loop does, for realistic file sizes.
    """
    limits = limits or {"power_grid": seconds, "infrastructure_monitoring": seconds}
    data = root / "DATA"
    study = load_study(STUDY_FILE)
    reg = Registry(data, create=True)
    rng = np.random.default_rng(1)
    rows = []
    people = []
    for pi in range(n_participants):
        p = reg.add_participant(study, simulated=simulated).pseudonym
        people.append(p)
        plan = reg.plan(p).plan
        for scenario, position, condition in plan.trials():
            att = reg.start_attempt(study, p, scenario, position, condition)
            limit = limits[scenario]
            sig = trial_signals(pi, scenario, condition, seconds, rng)
            exp = expected_metrics(sig, scenario, limit)
            out = outcome_of(exp, limit)
            if tamper == (p, scenario, condition):
                out["lambda_min_info_mean"] = exp["lambda_min_info_mean"] + 0.5
                out["switches_activated"] += 1
            path = data / att.path
            write_trial(
                path, metadata(p, scenario, condition, att.attempt, limit, operator=operator), sig, out, scene=scene
            )
            reg.complete_attempt(att.id, sha256(path), result=None)
            rows.append({"participant": p, "scenario": scenario, "condition": condition, "file": att.path, **exp})
        if questionnaires:
            ratings = {
                s: {c: int(min(10, max(0, RATING[s][c] + (pi % 3) - 1 + (c == "CG-V") * (pi % 2)))) for c in CONDITIONS}
                for s in RATING
            }
            preferred = {
                "power_grid": ("CG-H", "CG-V", "CG-H", "N", "CG-V")[pi % 5],
                "infrastructure_monitoring": ("CG-H", "CG-H", "N", "CG-V", "CG-H")[pi % 5],
            }
            reg.add_questionnaire(p, QuestionnaireAnswers(ratings, preferred), source="simulated", simulated=simulated)
    return Study(data=data, expected=pd.DataFrame(rows), participants=people)
