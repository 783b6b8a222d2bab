"""``--set`` parsing and protocol variants of ``navstudy sweep``."""

import pytest

from experiment.app.sweep import apply_variant, parse_setting, split_values, variants
from experiment.errors import UserError
from experiment.protocol import ProtocolError, parse_protocol, protocols_dir


def _scenarios():
    return tuple((name, (protocols_dir() / f"{name}.toml").read_text()) for name in
                 ("power_grid", "infrastructure_monitoring"))


def test_values_split_on_top_level_commas_only():
    assert split_values("-10,-50") == ["-10", "-50"]
    assert split_values('[1.0, 2.0],[3.0, 4.0], "a,b"') == ["[1.0, 2.0]", "[3.0, 4.0]", '"a,b"']
    s = parse_setting("world.true_start=[1.0, 1.0, 0.0],[0.5, 1.0, 0.0]")
    assert s.path == ("world", "true_start") and s.values == ([1.0, 1.0, 0.0], [0.5, 1.0, 0.0])


def test_settings_name_what_is_wrong():
    with pytest.raises(UserError, match="expected KEY=VALUE"):
        parse_setting("controller.mu")
    with pytest.raises(UserError, match="must be section.key"):
        parse_setting("mu=-10")
    with pytest.raises(UserError, match="not a TOML value"):
        parse_setting("controller.mu=minus ten")
    with pytest.raises(UserError, match="'patience_s' is not an operator parameter; expected one of .*patience"):
        parse_setting("operator.patience_s=5")
    s = parse_setting("power_grid:world.marker_distance=1.5,2.5")
    assert (s.scenario, s.key, s.values) == ("power_grid", "power_grid:world.marker_distance", (1.5, 2.5))


def test_variants_are_the_product_in_order_and_rewrite_only_their_keys():
    vs = variants([parse_setting("controller.mu=-10,-50"), parse_setting("power_grid:world.marker_distance=1.5"),
                   parse_setting("operator.attention=0.5,0.9")])
    first = "controller.mu=-10, power_grid:world.marker_distance=1.5, operator.attention="
    assert [v.label for v in vs][:2] == [first + "0.5", first + "0.9"]
    assert len(vs) == 4 and vs[3].operator_overrides == (("attention", 0.9),)
    base = _scenarios()
    out = dict(apply_variant(base, vs[2]))
    grid, mon = parse_protocol(out["power_grid"]), parse_protocol(out["infrastructure_monitoring"])
    assert grid.config.controller.mu == -50 and mon.config.controller.mu == -50
    assert grid.config.world.marker_distance == 1.5
    assert mon.config.world.marker_distance == parse_protocol(base[1][1]).config.world.marker_distance
    # the rest of the file, comments included, is as it was
    assert "# (paper) D1" in out["power_grid"]
    changed = [a for a, b in zip(base[0][1].splitlines(), out["power_grid"].splitlines(), strict=True) if a != b]
    assert len(changed) == 2 and all("mu" in c or "marker_distance" in c for c in changed)


def test_a_bad_value_or_table_is_named():
    with pytest.raises(ProtocolError, match="controller.mu"):
        apply_variant(_scenarios(), variants([parse_setting('controller.mu="steep"')])[0])
    with pytest.raises(UserError, match=r"has no \[nosuch\] table"):
        apply_variant(_scenarios(), variants([parse_setting("nosuch.key=1")])[0])
    with pytest.raises(UserError, match="no scenario 'tiles'"):
        apply_variant(_scenarios(), variants([parse_setting("tiles:world.marker_distance=1")])[0])
