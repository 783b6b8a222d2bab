"""Scenario protocols: the shipped files load with the paper's numbers; bad files get one clear line per problem;
resource bounds; the JSON Schema; ``navstudy protocol``; the module stays light."""

import argparse
import json
import math
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from experiment.app import protocol_commands
from experiment.errors import UserError
from experiment.protocol import (
    MAX_SAMPLES,
    MAX_STEPS,
    SCENARIO_NAMES,
    ProtocolError,
    load_protocol,
    parse_protocol,
    protocol_json_schema,
    protocols_dir,
    scenario_kind,
)
from experiment.world.configure import controller_config, plant_config

GOOD = (protocols_dir() / "power_grid.toml").read_text(encoding="utf-8")
GOOD_2 = (protocols_dir() / "infrastructure_monitoring.toml").read_text(encoding="utf-8")


def test_shipped_protocols_carry_the_papers_numbers():
    pg = load_protocol("power_grid")
    im = load_protocol("infrastructure_monitoring")
    for p in (pg, im):
        c = controller_config(p)
        s = c.sensor
        assert s.d1 == 1.5 and s.d2 == 2.5 and list(s.r_diag) == [1.0] * 4
        assert sorted(map(tuple, s.markers.tolist())) == sorted([(0, 2), (2, 0), (0, -2), (-2, 0)])
        assert c.length_desired == 10.0 and c.n_control == 12 and c.n_samples == 64
        assert plant_config(p).q0_estimate == (-0.4, 0.5, -0.3) and plant_config(p).dt == p.dt == 0.05
        assert repr(p.controller) == repr(c) and p.plant == plant_config(p)  # the loop's shorthand builds the same
    assert pg.time_limit == 90.0 and im.time_limit == 400.0
    assert plant_config(pg).q0_true == (1.0, 1.0, 0.0) and plant_config(im).q0_true == (0.0, 1.0, 0.0)
    assert controller_config(pg).user_task == "point" and controller_config(im).user_task == "centroid"
    assert len(pg.task.switch_positions) == 4
    assert im.task.centres().shape == (100, 2)
    assert pg.sha256 != im.sha256 and len(pg.sha256) == 64


def test_defaults_are_the_documented_ones():
    """A protocol with only the required keys takes every default (the paper's where it gives one)."""
    minimal = ('[protocol]\nscenario = "infrastructure_monitoring"\ntime_limit_s = 400\n'
               "[world]\ntrue_start = [0, 1, 0]\nestimated_start = [-0.4, 0.5, -0.3]\n"
               '[path]\nuser_task = "centroid"\n')
    p = parse_protocol(minimal, "minimal.toml")
    c, plant = controller_config(p), plant_config(p)
    assert (c.n_control, c.n_samples, c.period, c.length_desired, c.mu) == (12, 64, 20.0, 10.0, -10.0)
    assert math.isinf(c.user_leash) and c.feedback_projection == "user" and c.measurement_rate == 20.0
    assert plant.P0_diag == (1.0, 1.0, 0.25) and plant.actuation_noise_std == (0.02, 0.02) and plant.dt == 0.05
    assert (p.feedback.arrow_scale, p.feedback.force_gain, p.feedback.force_max) == (1.0, 2.0, 3.0)
    assert (p.recording.path_hz, p.recording.scene_hz) == (1.0, 2.0)
    centres = p.task.centres()
    assert centres.shape == (100, 2) and not centres.flags.writeable
    np.testing.assert_allclose(centres[[0, 1, 10, 99]], [[-2.25, -2.25], [-1.75, -2.25], [-2.25, -1.75], [2.25, 2.25]])
    assert p.layout.switches is None and np.array_equal(p.layout.tiles, centres)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (("control_points = 12", "control_points = 3"), "f.toml: path.control_points: must be ≥ 6, got 3"),
        (("length = 10.0", "lenght = 10.0"),
         "f.toml: path.lenght: unknown key; the keys of [path] are length, period_s, control_points, samples"),
        (("mu = -10.0", "mu = 3"), "f.toml: controller.mu: must be < -1, got 3"),
        (('user_task = "point"', 'user_task = "centroid"'),
         "f.toml: path.user_task: must be 'point' for scenario 'power_grid'"),
        (("true_start = [1.0, 1.0, 0.0]", "true_start = [1.0, 1.0]"),
         "f.toml: world.true_start: must have 3 items, got [1.0, 1.0]"),
        (("time_limit_s = 90.0", ""), "f.toml: protocol.time_limit_s: missing (trial time limit, s"),
        (("[rates]", "[extras]\nx = 1\n[rates]"), "f.toml: [extras]: unknown section; the sections are [protocol]"),
        (("[world]\n", ""), "f.toml: protocol.marker_distance: unknown key; the keys of [protocol] are scenario, "
                             "title, time_limit_s\nf.toml: protocol.measurement_variance_rate: unknown key"),
        (("weight_full_below = 1.5", "weight_full_below = 3.0"),
         "f.toml: world.weight_full_below: must be less than weight_zero_above = 2.5 (D1 < D2), got 3.0"),
        (("order = [0, 1, 2, 3]", "order = [0, 1, 1, 3]"),
         "f.toml: power_grid.order: must list each switch index 0..3 once, got [0, 1, 1, 3]"),
        (('scenario = "power_grid"', 'scenario = "maze"'),
         "f.toml: protocol.scenario: must be 'power_grid' or 'infrastructure_monitoring', got 'maze'"),
        (("[rates]", "[rates"), "f.toml: not valid TOML"),
        (("samples = 64", "samples = 'many'"), "f.toml: path.samples: must be an integer, got 'many'"),
        (("samples = 64", "samples = 64.0"), "f.toml: path.samples: must be an integer, got 64.0"),
        (("mu = -10.0", "mu = true"), "f.toml: controller.mu: must be a number, got True"),
        (("k_cg = 2.0", 'k_cg = "2.0"'), "f.toml: controller.k_cg: must be a number, got '2.0'"),
        (("mu = -10.0", "mu = nan"), "f.toml: controller.mu: must be a finite number (not nan or inf), got nan"),
        (("true_start = [1.0, 1.0, 0.0]", "true_start = [1.0, inf, 0.0]"),
         "f.toml: world.true_start[1]: must be a finite number (not nan or inf), got inf"),
        (("initial_covariance_diag = [2.0, 2.0, 0.5]", "initial_covariance_diag = [2.0, 0.0, 0.5]"),
         "f.toml: world.initial_covariance_diag[1]: must be > 0, got 0.0"),
        (("switches = [[2.0, 2.0],", "switches = [[2.0, 2.0, 0.0],"),
         "f.toml: power_grid.switches[0]: must be a point [x, y], got [2.0, 2.0, 0.0]"),
        (('feedback_projection = "user"', 'feedback_projection = "both"'),
         "f.toml: controller.feedback_projection: must be 'user' or 'paper', got 'both'"),
        (("[power_grid]", "[infrastructure_monitoring]\ntiles_x = 3\n\n[power_grid]"),
         "f.toml: infrastructure_monitoring: is the section of scenario 'infrastructure_monitoring'; "
         "this is a 'power_grid' protocol"),
        (("[recording]\npath_hz = 1.0", "recording = 3\n[recording]\npath_hz = 1.0"),
         "f.toml: feedback.recording: unknown key; the keys of [feedback] are arrow_scale"),
    ],
)
def test_bad_protocols_name_file_key_value_and_expectation(edit, message):
    old, new = edit
    assert old in GOOD
    with pytest.raises(ProtocolError) as info:
        parse_protocol(GOOD.replace(old, new, 1), "f.toml")
    assert str(info.value).startswith(message), str(info.value)
    assert "pydantic" not in str(info.value) and "Input should" not in str(info.value)


def test_missing_sections_say_which_keys_they_need():
    with pytest.raises(ProtocolError) as info:
        parse_protocol('[protocol]\nscenario = "power_grid"\ntime_limit_s = 90\n', "f.toml")
    assert str(info.value).splitlines() == [
        "f.toml: [world]: missing section (its keys true_start, estimated_start have no default)",
        "f.toml: [path]: missing section (its key user_task has no default)",
    ]


def test_several_problems_one_line_each():
    text = GOOD.replace("mu = -10.0", "mu = 3").replace("samples = 64", "samples = 8").replace("beta = 1.0", "bta = 1")
    with pytest.raises(ProtocolError) as info:
        parse_protocol(text, "f.toml")
    lines = str(info.value).splitlines()
    assert lines == [
        "f.toml: path.samples: must be ≥ 16, got 8",
        "f.toml: controller.mu: must be < -1, got 3",
        "f.toml: controller.bta: unknown key; the keys of [controller] are mu, k_coherency, k_regularity, k_length, "
        "k_user, k_cg, cg_rate_max, point_rate_max, saturation, user_leash, v_min, v_guard, beta, ekf_update, "
        "max_point_step, max_substeps, rank_eps, sigma0, lambda_max, feedback_projection",
    ]


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (("samples = 64", "samples = 1000000"), f"f.toml: path.samples: must be ≤ {MAX_SAMPLES}, got 1000000"),
        (("control_points = 12", "control_points = 100000"), "f.toml: path.control_points: must be ≤ 100, got 100000"),
        (("control_hz = 20.0", "control_hz = 1e6"), "f.toml: rates.control_hz: must be ≤ 1000, got 1000000.0"),
        (("time_limit_s = 90.0", "time_limit_s = 1e9"),
         "f.toml: protocol.time_limit_s: must be ≤ 3600, got 1000000000.0"),
        (("period_s = 20.0", "period_s = 1e30"), "f.toml: path.period_s: must be ≤ 3600, got 1e+30"),
        (("switches = [[2.0, 2.0], [-2.0, 2.0], [-2.0, -2.0], [2.0, -2.0]]\norder = [0, 1, 2, 3]",
          "switches = [" + ", ".join(["[0.0, 0.0]"] * 5000) + "]"),
         "f.toml: power_grid.switches: must have at most 100 items (a resource bound), got a list of 5000 items"),
        (("marker_distance = 2.0", "marker_distance = 1e300"),
         "f.toml: world.marker_distance: must be ≤ 1000, got 1e+300"),
    ],
)
def test_resource_bounds_are_refused_with_the_bound_in_the_message(edit, message):
    old, new = edit
    assert old in GOOD
    with pytest.raises(ProtocolError) as info:
        parse_protocol(GOOD.replace(old, new, 1), "f.toml")
    assert str(info.value).startswith(message), str(info.value)


def test_steps_of_a_trial_are_bounded_and_at_least_one():
    with pytest.raises(ProtocolError) as info:  # 400 s at 1000 Hz
        parse_protocol(GOOD_2.replace("control_hz = 20.0", "control_hz = 1000.0"), "f.toml")
    assert str(info.value) == (f"f.toml: protocol.time_limit_s: must be ≤ 200 s at rates.control_hz = 1000 (at most "
                               f"{MAX_STEPS} control steps a trial), got 400")
    assert parse_protocol(GOOD.replace("control_hz = 20.0", "control_hz = 1000.0"), "f.toml").dt == 0.001  # 90 s
    with pytest.raises(ProtocolError, match=r"time_limit_s: must be at least one control step \(1000 s at "):
        parse_protocol(GOOD.replace("control_hz = 20.0", "control_hz = 0.001"), "f.toml")


def test_tile_counts_are_bounded_and_the_grid_or_a_list_not_both():
    for edit, message in [
        (("tiles_x = 10", "tiles_x = 100000"), "f.toml: infrastructure_monitoring.tiles_x: must be ≤ 100, got 100000"),
        (("x_range = [-4.05, 4.05]", "x_range = [4.05, -4.05]"),
         "f.toml: infrastructure_monitoring.x_range: must be [low, high] with low < high, got [4.05, -4.05]"),
        (("visit_radius = 0.2", "visit_radius = 0.2\ntile_centres = [[0, 0]]"),
         "f.toml: infrastructure_monitoring.tile_centres: give either tile_centres or the grid (tiles_x, tiles_y, "
         "x_range, y_range), not both"),
    ]:
        with pytest.raises(ProtocolError) as info:
            parse_protocol(GOOD_2.replace(*edit, 1), "f.toml")
        assert str(info.value).startswith(message), str(info.value)
    listed = "\n".join(line for line in GOOD_2.splitlines() if not line.startswith(("tiles_", "x_range", "y_range")))
    p = parse_protocol(listed + "\ntile_centres = [[0.0, 0.0], [1.0, 0.5]]\n", "listed.toml")
    np.testing.assert_array_equal(p.task.centres(), [[0.0, 0.0], [1.0, 0.5]])


def test_missing_file_and_unknown_name(tmp_path: Path):
    with pytest.raises(ProtocolError, match="no such protocol file"):
        load_protocol(tmp_path / "nope.toml")
    with pytest.raises(ProtocolError, match="give a .toml file or one of the scenarios power_grid, infrastructure"):
        load_protocol("maze")
    (tmp_path / "dir.toml").mkdir()
    with pytest.raises(ProtocolError, match="dir.toml: cannot be read"):
        load_protocol(tmp_path / "dir.toml")
    (tmp_path / "latin1.toml").write_bytes(b"title = '\xe9'")
    with pytest.raises(ProtocolError, match="latin1.toml: cannot be read"):
        load_protocol(tmp_path / "latin1.toml")


def test_cli_reports_a_bad_protocol_without_a_traceback(tmp_path: Path, capsys):
    from experiment.app.cli import main

    bad = tmp_path / "bad.toml"
    bad.write_text(GOOD.replace("samples = 64", "samples = 'many'"), encoding="utf-8")
    code = main(["trial", "--scenario", "power_grid", "--condition", "N", "--protocol", str(bad),
                 "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2
    assert "bad.toml: path.samples: must be an integer, got 'many'" in err
    assert "Traceback" not in err


def test_user_leash_is_shipped_and_a_protocol_without_it_has_eq_10_as_written():
    for scenario in SCENARIO_NAMES:
        assert controller_config(load_protocol(scenario)).user_leash == 1.0
        text = (protocols_dir() / f"{scenario}.toml").read_text(encoding="utf-8")
        older = "\n".join(line for line in text.splitlines() if not line.startswith("user_leash"))
        assert math.isinf(controller_config(parse_protocol(older, "older")).user_leash)  # logs from before the key
    with pytest.raises(ProtocolError, match="controller.user_leash: must be > 0, got -1.0"):
        parse_protocol(text.replace("user_leash = 1.0", "user_leash = -1.0"), "bad")


def _without_the_newer_keys(text: str) -> str:
    """The shipped protocol as it was written before the noise-density, saturation and filter keys."""
    text = re.sub(r"(?m)^(saturation|v_guard|ekf_update|measurement_variance_rate) = .*\n", "", text)
    return re.sub(r"(?m)^actuation_noise_density = .*$", "actuation_noise_std = [0.05, 0.25]", text)


def test_the_newer_noise_and_saturation_keys_default_to_what_older_logs_ran_with():
    from experiment.control.saturation import SATURATION_RULES
    from experiment.protocol import ControllerSection

    older = parse_protocol(_without_the_newer_keys(GOOD), "older.toml")
    c, plant = controller_config(older), plant_config(older)
    assert (c.saturation, c.v_guard, c.measurement_variance_rate, plant.actuation_noise_density, c.ekf_update) == (
        "uniform", 0.0, None, None, "first_order")
    assert (c.max_point_step, c.max_substeps, c.rank_eps, c.sigma0, c.lambda_max) == (0.08, 8, 1e-9, 1e-3, 1e-2)
    shipped = load_protocol("power_grid")
    c, plant = controller_config(shipped), plant_config(shipped)
    assert (c.saturation, c.v_guard, c.measurement_variance_rate, plant.actuation_noise_density, c.ekf_update) == (
        "stack", 0.01, 20.0, (1.25e-4, 3.125e-3), "second_order")
    # the density is exactly the older per-step std at 20 Hz: σ² = q / dt
    assert np.allclose(np.sqrt(np.array(plant.actuation_noise_density) / plant.dt), [0.05, 0.25], rtol=1e-12)
    assert set(ControllerSection.model_fields["saturation"].annotation.__args__) == set(SATURATION_RULES)


def test_with_time_limit_rewrites_the_text():
    p = load_protocol("power_grid")
    q = p.with_time_limit(8.0)
    assert q.time_limit == 8.0 and q.text != p.text and q.sha256 != p.sha256
    assert tomllib.loads(q.text)["protocol"]["time_limit_s"] == 8.0
    assert q.text.replace("time_limit_s = 8.0 ", "time_limit_s = 90.0") == p.text  # that value only, comment kept
    assert p.with_time_limit(1234.5).text.replace("1234.5", "90.0", 1) == p.text
    assert q.config.model_copy(update={"protocol": p.config.protocol}) == p.config


def test_json_schema_agrees_with_the_models():
    schema = protocol_json_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    json.dumps(schema, allow_nan=False)  # plain JSON: no Infinity/NaN defaults
    for text in (GOOD, GOOD_2):
        jsonschema.validate(tomllib.loads(text), schema)
    for bad in (GOOD.replace("mu = -10.0", "mu = 3"), GOOD.replace("length = 10.0", "lenght = 10.0"),
                GOOD.replace("samples = 64", "samples = 100000"), GOOD.replace('user_task = "point"', "user_task = 1")):
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(tomllib.loads(bad), schema)
        with pytest.raises(ProtocolError):
            parse_protocol(bad, "bad")
    assert schema["$defs"]["PathSection"]["properties"]["control_points"]["description"].startswith("N,")


def _run_protocol_command(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="navstudy")
    protocol_commands.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return args.func(args)


def test_protocol_command_prints_the_schema_and_summarises_a_file(tmp_path: Path, capsys):
    assert _run_protocol_command(["protocol", "--schema"]) == 0
    assert json.loads(capsys.readouterr().out) == protocol_json_schema()
    assert _run_protocol_command(["protocol", "power_grid"]) == 0
    out = capsys.readouterr().out
    assert "power_grid.toml: a valid protocol" in out and "4 switches at (2, 2), (-2, 2), (-2, -2), (2, -2)" in out
    assert "control at 20 Hz (1800 steps)" in out and "\n  defaults used: " in out
    f = tmp_path / "short.toml"
    f.write_text(GOOD_2.replace("[recording]\npath_hz = 1.0\nscene_hz = 2.0\n", "").replace("samples = 64\n", ""))
    assert _run_protocol_command(["protocol", str(f)]) == 0
    out = capsys.readouterr().out
    defaults = out.split("defaults used: ")[1].strip().split(", ")
    assert "100 tiles (10 × 10)" in out and {"path.samples", "[recording]"} <= set(defaults)
    assert not {"path.length", "infrastructure_monitoring.tile_centres", "[power_grid]"} & set(defaults)
    f.write_text(GOOD.replace("mu = -10.0", "mu = 3"))
    with pytest.raises(UserError, match=r"short.toml: controller.mu: must be < -1, got 3"):
        _run_protocol_command(["protocol", str(f)])
    with pytest.raises(UserError, match="give a protocol file"):
        _run_protocol_command(["protocol"])


def test_scenario_names_and_aliases():
    assert scenario_kind("infrastructure_monitoring") == scenario_kind(" Monitoring ") == scenario_kind("#2")
    assert scenario_kind("power-grid") == "power_grid" and scenario_kind("maze") == "unknown"


def test_the_protocol_module_and_the_metrics_do_not_load_the_controller_or_numba():
    code = ("import sys, experiment.protocol, experiment.log.metrics; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'numba' "
            "or m.startswith(('experiment.control', 'experiment.world'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


_VALUES = st.one_of(
    st.integers(-10**12, 10**12), st.floats(allow_nan=True, allow_infinity=True), st.booleans(),
    st.text(max_size=5), st.lists(st.floats(-1e3, 1e3), max_size=4), st.lists(st.lists(st.integers(-3, 3)), max_size=3),
)
_KEYS = [line.split("=")[0].strip() for line in GOOD.splitlines() if "=" in line and not line.startswith("#")]


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return str(v)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(key=st.sampled_from(_KEYS), value=_VALUES, cut=st.integers(0, len(GOOD)))
def test_fuzzed_protocols_raise_only_protocol_errors(key, value, cut):
    lines = [f"{key} = {_toml_value(value)}" if line.split("=")[0].strip() == key else line
             for line in GOOD.splitlines()]
    for text in ("\n".join(lines), GOOD[:cut]):
        try:
            p = parse_protocol(text, "fuzz.toml")
        except ProtocolError as exc:
            assert str(exc).startswith("fuzz.toml: ") and "Traceback" not in str(exc)
        else:
            controller_config(p), plant_config(p), p.task.layout()  # what is accepted can be built
