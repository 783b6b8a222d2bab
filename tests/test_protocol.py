"""Scenario protocols: the shipped files load with the paper's numbers; bad files get one clear message."""

from pathlib import Path

import pytest

from experiment.protocol import ProtocolError, load_protocol, parse_protocol, protocols_dir

GOOD = (protocols_dir() / "power_grid.toml").read_text(encoding="utf-8")


def test_shipped_protocols_carry_the_papers_numbers():
    pg = load_protocol("power_grid")
    im = load_protocol("infrastructure_monitoring")
    for p in (pg, im):
        s = p.controller.sensor
        assert s.d1 == 1.5 and s.d2 == 2.5 and list(s.r_diag) == [1.0] * 4
        assert sorted(map(tuple, s.markers.tolist())) == sorted([(0, 2), (2, 0), (0, -2), (-2, 0)])
        assert p.controller.length_desired == 10.0
        assert p.plant.q0_estimate == (-0.4, 0.5, -0.3)
    assert pg.time_limit == 90.0 and im.time_limit == 400.0
    assert pg.plant.q0_true == (1.0, 1.0, 0.0) and im.plant.q0_true == (0.0, 1.0, 0.0)
    assert pg.controller.user_task == "point" and im.controller.user_task == "centroid"
    assert len(pg.task.switch_positions) == 4
    assert im.task.centres().shape == (100, 2)
    assert pg.sha256 != im.sha256 and len(pg.sha256) == 64


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda t: t.replace("control_points = 12", "control_points = 3"),
         "f.toml: [path] control_points = 3: expected an integer ≥ 6 (N)"),
        (lambda t: t.replace("length = 10.0", "lenght = 10.0"),
         "f.toml: unknown key [path] lenght; the keys of [path] are length, period_s"),
        (lambda t: t.replace("mu = -10.0", "mu = 5"),
         "f.toml: [controller] mu = 5: expected a number < −1 (e.g. −10) (Schatten exponent μ ≪ −1)"),
        (lambda t: t.replace('user_task = "point"', 'user_task = "centroid"'),
         "f.toml: [path] user_task = 'centroid': expected 'point' for scenario 'power_grid'"),
        (lambda t: t.replace("true_start = [1.0, 1.0, 0.0]", "true_start = [1.0, 1.0]"),
         "f.toml: [world] true_start = [1.0, 1.0]: expected [x, y, θ] (three numbers)"),
        (lambda t: t.replace("time_limit_s = 90.0", ""),
         "f.toml: missing key [protocol] time_limit_s"),
        (lambda t: t + "\n[extras]\nx = 1\n", "f.toml: unknown section [extras]; the sections are [protocol]"),
        (lambda t: t.replace("weight_full_below = 1.5", "weight_full_below = 3.0"),
         "f.toml: [world] weight_full_below = 3.0: expected less than weight_zero_above = 2.5 (D1 < D2)"),
        (lambda t: t.replace("order = [0, 1, 2, 3]", "order = [0, 1, 1, 3]"),
         "f.toml: power_grid.order: expected a permutation of 0..3, got [0, 1, 1, 3]"),
        (lambda t: t.replace('scenario = "power_grid"', 'scenario = "maze"'),
         "f.toml: [protocol] scenario = 'maze': expected one of 'power_grid', 'infrastructure_monitoring'"),
        (lambda t: t.replace("[rates]", "[rates"), "f.toml: not valid TOML"),
    ],
)
def test_bad_protocols_name_file_key_value_and_expectation(edit, message):
    with pytest.raises(ProtocolError) as info:
        parse_protocol(edit(GOOD), "f.toml")
    assert str(info.value).startswith(message), str(info.value)


def test_missing_file_and_unknown_name(tmp_path: Path):
    with pytest.raises(ProtocolError, match="no such protocol file"):
        load_protocol(tmp_path / "nope.toml")
    with pytest.raises(ProtocolError, match="give a .toml file or one of the scenarios power_grid, infrastructure"):
        load_protocol("maze")


def test_cli_reports_a_bad_protocol_without_a_traceback(tmp_path: Path, capsys):
    from experiment.app.cli import main

    bad = tmp_path / "bad.toml"
    bad.write_text(GOOD.replace("samples = 64", "samples = 'many'"), encoding="utf-8")
    code = main(["trial", "--scenario", "power_grid", "--condition", "N", "--protocol", str(bad),
                 "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2
    assert "bad.toml: [path] samples = 'many': expected an integer ≥ 16" in err
    assert "Traceback" not in err


def test_user_leash_is_shipped_and_a_protocol_without_it_has_eq_10_as_written():
    import math

    for scenario in ("power_grid", "infrastructure_monitoring"):
        assert load_protocol(scenario).controller.user_leash == 1.0
        text = (protocols_dir() / f"{scenario}.toml").read_text(encoding="utf-8")
        older = "\n".join(line for line in text.splitlines() if not line.startswith("user_leash"))
        assert math.isinf(parse_protocol(older, "older").controller.user_leash)  # logs from before the key
    with pytest.raises(ProtocolError, match="user_leash"):
        parse_protocol(text.replace("user_leash = 1.0", "user_leash = -1.0"), "bad")
