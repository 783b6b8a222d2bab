"""navstudy bench: it runs, prints its table, writes every number as JSON, and its gradient check holds."""

import json
import math

import pytest

from experiment.app import cli
from experiment.protocol import load_protocol

KEYS = {
    "step_us_median", "step_us_p99", "gradient_us_median", "gradient_fd_us_median", "gradient_speedup",
    "gradient_rel_error", "operator_act_us_median", "operator_act_us_p99", "realtime_factor",
    "realtime_factor_recorded", "recorded_over_unrecorded", "log_mb_per_minute", "samples", "control_points",
    "control_hz", "cores",
}
LIVE = {"device_period_us_median", "device_period_us_p99", "control_jitter_ms_p99", "watchdog_ms_max"}


def test_bench_prints_and_writes_json(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert cli.main(["bench", "--steps", "100", "--live-seconds", "2", "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "control step, median" in printed and "simulated operator step, median" in printed
    result = json.loads(out.read_text())
    assert set(result) >= KEYS
    for key in KEYS:
        assert math.isfinite(result[key]) and result[key] > 0, key
    assert result["step_us_p99"] >= result["step_us_median"]
    assert result["gradient_rel_error"] < 1e-5  # the analytic gradient agrees with central differences
    assert result["control_hz"] == pytest.approx(1.0 / load_protocol("power_grid").plant.dt)
    assert result["samples"] >= result["control_points"]
    from experiment.devices.fake_sdk import compiler

    if compiler() is not None:  # the live numbers need the fake Omega.6 (a C compiler); measured, not judged
        assert "device thread period, p99" in printed and "watchdog, stall to zero force" in printed
        for key in LIVE:
            assert math.isfinite(result[key]) and result[key] > 0, key
        assert result["device_period_us_p99"] >= result["device_period_us_median"]
        assert result["watchdog_stalls"] >= 20


def test_bench_refuses_too_few_steps(capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(["bench", "--steps", "3"])
    assert info.value.code == 2
    assert "--steps" in capsys.readouterr().err


def test_bench_does_not_replace_a_json_file_unless_forced(tmp_path, capsys):
    out = tmp_path / "bench.json"
    out.write_text("{}\n")
    assert cli.main(["bench", "--steps", "100", "--json", str(out)]) == 2
    assert "exists; it is not replaced unless you give --force" in capsys.readouterr().err
    assert out.read_text() == "{}\n"
