"""navstudy inspect: the summary of a trial log (complete and salvaged), text and JSON, and its errors."""

import json
import math
from pathlib import Path

import pytest

from experiment.app import cli
from experiment.devices import SimulatedDevice
from experiment.log import format as lf
from experiment.log.reader import read_trial
from experiment.operators.population import sample_operator_params
from experiment.protocol import load_protocol, parse_protocol, protocols_dir
from experiment.replay.inspect import format_inspection, inspect_trial
from experiment.replay.verify import trial_metrics
from experiment.trial import TrialInfo, run_trial


def short(scenario: str, limit: float = 6.0):
    text = (protocols_dir() / f"{scenario}.toml").read_text(encoding="utf-8")
    full = load_protocol(scenario).time_limit
    return parse_protocol(text.replace(f"time_limit_s = {full!r}", f"time_limit_s = {limit!r}"), "short")


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("inspect")
    out = {}
    for scenario, op, cond, seed in [("power_grid", "power_grid", "CG-V", 11),
                                     ("infrastructure_monitoring", "monitoring", "N", 12)]:
        p = d / f"{scenario}.mcap"
        run_trial(short(scenario), cond, seed, SimulatedDevice(sample_operator_params(seed), op, seed), out=p,
                  info=TrialInfo("P42", 2), fsync=False)
        out[scenario] = p
    data = out["infrastructure_monitoring"].read_bytes()
    cut = d / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    out["cut"] = cut
    return out


def test_inspect_a_complete_trial(files, capsys):
    p = files["power_grid"]
    info = inspect_trial(p)
    log = read_trial(p)
    assert (info["pseudonym"], info["scenario"], info["condition"], info["seed"], info["attempt"]) == (
        "P42", "power_grid", "CG-V", "11", "2")
    assert info["software_version"] and info["status"] == "complete" and info["complete"] and not info["salvaged"]
    assert info["duration_s"] == pytest.approx(6.0)
    assert {t: c["messages"] for t, c in info["channels"].items()} == {t: len(m) for t, m in log.messages.items()}
    assert info["channels"][lf.TOPIC_TRUTH_POSE]["schema"] == "foxglove.PoseInFrame"
    assert info["metrics_from"].startswith("logged")
    beside = {k: v for k, v in info["metrics"].items() if k not in log.payloads(lf.TOPIC_OUTCOME)[0]}
    assert {k: v for k, v in info["metrics"].items() if k not in beside} == log.payloads(lf.TOPIC_OUTCOME)[0]
    nees = [m["nees"] for m in log.payloads(lf.TOPIC_DIAGNOSTICS)]  # beside λ_min: from /controller/diagnostics
    assert beside["nees_mean"] == pytest.approx(sum(nees) / len(nees)) and len(nees) == 6 * 20
    assert set(beside) == {"lambda_min_position_info_mean", "nees_mean", "nees_median", "heading_error_mean_rad",
                           "cap_higher_task_fraction"}
    assert cli.main(["inspect", str(p)]) == 0
    text = capsys.readouterr().out
    for needle in ("P42", "power_grid", "CG-V", "complete", "/estimate/covariance", "mean λ_min(P⁻¹)",
                   "switches activated", "6.00 s", "mean NEES (3 if consistent)"):
        assert needle in text, needle


def test_inspect_json(files, capsys):
    assert cli.main(["inspect", str(files["infrastructure_monitoring"]), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["scenario"] == "infrastructure_monitoring" and info["condition"] == "N"
    assert {"tiles_real", "tiles_estimated", "tile_difference", "lambda_min_info_mean"} <= set(info["metrics"])
    assert info["channels"]["/operator/command"]["messages"] == 120


def test_inspect_a_salvaged_trial(files, capsys):
    info = inspect_trial(files["cut"])
    assert info["status"] == "salvaged" and not info["complete"] and info["salvaged"]
    assert info["notes"] and any("salvaged" in n for n in info["notes"])
    assert "/trial/outcome" not in info["channels"]
    assert info["metrics_from"].startswith("recomputed")
    m = info["metrics"]
    assert m["completed"] is None and m["ended_by"] == "unknown" and math.isfinite(m["lambda_min_info_mean"])
    assert "completion_time_s" not in m  # a cut trial has no completion time
    json.dumps(m, allow_nan=False)  # no NaN for the metrics that do not apply
    assert 0 < m["duration_s"] < 6.0
    text = format_inspection(info)
    assert "salvaged" in text and "notes" in text and "recomputed" in text


@pytest.mark.parametrize("scenario", ["power_grid", "infrastructure_monitoring"])
def test_recomputed_metrics_match_the_logged_outcome(files, scenario):
    log = read_trial(files[scenario])
    logged = log.payloads(lf.TOPIC_OUTCOME)[0]
    del log.messages[lf.TOPIC_OUTCOME]
    again, where = trial_metrics(log)
    assert where.startswith("recomputed")
    for key in ("lambda_min_info_mean", "estimation_error_mean_m", "path_length_m", "operator_effort",
                "duration_s"):
        assert again[key] == pytest.approx(logged[key], rel=1e-9), key
    for key in ("switches_activated", "tiles_real", "tiles_estimated", "tile_difference", "completed", "ended_by"):
        if key in logged:
            assert again[key] == logged[key], key
    for key in ("completion_time_s", "completion_time_normalized"):
        assert again[key] == pytest.approx(logged[key], abs=0.05), key  # within a control step


def test_inspect_errors(tmp_path, capsys):
    assert cli.main(["inspect", str(tmp_path / "missing.mcap")]) == 2
    err = capsys.readouterr().err
    assert "no trial log" in err and err.count("\n") == 1
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    assert cli.main(["inspect", str(empty)]) == 2
    assert "empty file" in capsys.readouterr().err


def test_a_cut_log_of_an_unknown_scenario_and_limit_is_not_called_finished(files):
    log = read_trial(files["cut"])
    log.metadata["scenario"] = "a_lab_scenario"
    del log.metadata["time_limit_s"]
    m, where = trial_metrics(log)
    assert where.startswith("recomputed")
    assert m["completed"] is None and m["ended_by"] == "unknown" and m["time_limit_s"] is None
    json.dumps(m, allow_nan=False)
