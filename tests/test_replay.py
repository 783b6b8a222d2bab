"""Replay: verify (exact re-simulation), counterfactual re-runs, the HTML player, the GIF, the CLI."""

import argparse
import hashlib
import json
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from experiment import build_id
from experiment.app import cli
from experiment.app import replay_commands as replay_cli
from experiment.devices import SimulatedDevice
from experiment.log import format as lf
from experiment.log.reader import read_trial
from experiment.log.writer import TrialWriter
from experiment.operators.population import sample_operator_params
from experiment.protocol import load_protocol, parse_protocol, protocols_dir
from experiment.replay.player import player_data, write_gif, write_html
from experiment.replay.verify import (
    TrialFileError,
    counterfactual,
    first_field_difference,
    load_trial,
    status_line,
    verify,
)
from experiment.trial import TrialInfo, run_trial

LIMIT = 8.0


def short(scenario: str, limit: float = LIMIT):
    text = (protocols_dir() / f"{scenario}.toml").read_text(encoding="utf-8")
    full = load_protocol(scenario).time_limit
    return parse_protocol(text.replace(f"time_limit_s = {full!r}", f"time_limit_s = {limit!r}"), "short")


def make_trial(path: Path, scenario: str, condition: str, seed: int) -> Path:
    op = "power_grid" if scenario == "power_grid" else "monitoring"
    run_trial(short(scenario), condition, seed, SimulatedDevice(sample_operator_params(seed), op, seed), out=path,
              info=TrialInfo("P07", 1), fsync=False)
    return path


CASES = [("power_grid", "CG-V", 3), ("power_grid", "N", 4), ("infrastructure_monitoring", "CG-H", 5),
         ("infrastructure_monitoring", "CG-N", 6)]


@pytest.fixture(scope="module")
def trials(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("trials")
    return {f"{s}-{c}": make_trial(d / f"{s}_{c}_{seed}.mcap", s, c, seed) for s, c, seed in CASES}


def copy_with(src: Path, dst: Path, *, change=None, metadata=None) -> Path:
    """A new MCAP file with the same metadata and messages (file order), one payload changed by ``change``."""
    with open(src, "rb") as f:
        reader = make_reader(f)
        md = next(m.metadata for m in reader.iter_metadata() if m.name == lf.METADATA_NAME)
        records = [(ch.topic, msg.log_time, json.loads(msg.data)) for _, ch, msg in reader.iter_messages(
            log_time_order=False)]
    md = dict(md, **(metadata or {}))
    counts: dict[str, int] = {}
    with TrialWriter(dst, md, fsync=False) as w:
        for topic, t, payload in records:
            i = counts.get(topic, 0)
            counts[topic] = i + 1
            if change is not None:
                payload = change(topic, i, payload)
            w.write(topic, t, payload)
    return dst


def truncate(src: Path, dst: Path, fraction: float = 0.6) -> Path:
    data = src.read_bytes()
    dst.write_bytes(data[: int(len(data) * fraction)])
    return dst


def run_cli(argv, capsys):
    code = cli.main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


# -- verify ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("case", [f"{s}-{c}" for s, c, _ in CASES])
def test_every_written_trial_verifies_identical(trials, case):
    res = verify(trials[case])
    assert res.identical, res.report()
    assert res.differing_messages == 0 and not res.prefix_only
    log = read_trial(trials[case])
    assert res.messages_compared == log.message_count
    assert set(res.compared) == set(log.messages)
    assert "identical" in res.report()


def test_the_wall_clock_metadata_is_not_compared(trials, tmp_path):
    other = copy_with(trials["power_grid-CG-V"], tmp_path / "copy.mcap",
                      metadata={"wall_clock_start": "2001-01-01T00:00:00.000000Z"})
    assert verify(other).identical


def test_an_altered_message_is_caught_with_topic_and_field(trials, tmp_path, capsys):
    def change(topic, i, p):
        if topic == lf.TOPIC_ESTIMATE_POSE and i == 50:
            p["pose"]["position"]["x"] = p["pose"]["position"]["x"] + 1e-12
        return p

    bad = copy_with(trials["power_grid-CG-V"], tmp_path / "altered.mcap", change=change)
    res = verify(bad)
    assert not res.identical
    d = res.first_difference
    assert (d.topic, d.index, d.field) == (lf.TOPIC_ESTIMATE_POSE, 50, "pose.position.x")
    assert d.logged != d.resimulated and abs(d.logged - d.resimulated) < 1e-9
    assert d.log_time_ns == 51 * 50_000_000
    assert res.differing_messages == 1
    code, out, _ = run_cli(["replay", str(bad), "--verify"], capsys)
    assert code == 1
    assert "DIFFERENT" in out and "/estimate/pose" in out and "pose.position.x" in out and "2.550 s" in out


def test_an_altered_scene_entity_names_the_entity(trials, tmp_path):
    def change(topic, i, p):
        if topic == lf.TOPIC_SCENE and i == 3:
            for e in p["entities"]:
                if e["id"] == "switches":
                    e["cubes"][2]["color"]["r"] = 0.0
        return p

    res = verify(copy_with(trials["power_grid-N"], tmp_path / "scene.mcap", change=change))
    assert not res.identical
    assert res.first_difference.topic == lf.TOPIC_SCENE
    assert re.fullmatch(r"entities\[\d\]\(switches\)\.cubes\[2\]\.color\.r", res.first_difference.field)


def test_exact_comparison_rules():
    assert first_field_difference({"a": [1.0, {"b": 2}]}, {"a": [1.0, {"b": 2}]}) is None
    assert first_field_difference({"a": 0.0}, {"a": -0.0})[0] == "a"
    assert first_field_difference({"a": 1}, {"a": 1.0})[0] == "a"
    assert first_field_difference({"a": True}, {"a": 1})[0] == "a"
    path, x, y = first_field_difference({"a": [1, 2]}, {"a": [1, 2, 3]})
    assert path == "a[2]" and y == 3
    assert first_field_difference({"a": 1, "b": 2}, {"a": 1})[0] == "b"


def test_a_salvaged_file_verifies_as_far_as_it_goes(trials, tmp_path, capsys):
    cut = truncate(trials["infrastructure_monitoring-CG-H"], tmp_path / "cut.mcap")
    log = load_trial(cut)
    assert log.salvaged and log.payloads(lf.TOPIC_OPERATOR_COMMAND)
    res = verify(log)
    assert res.identical and res.prefix_only, res.report()
    assert any("salvaged" in n for n in res.notes)
    code, out, _ = run_cli(["replay", str(cut), "--verify"], capsys)
    assert code == 0 and "identical" in out and "salvaged prefix" in out


def test_a_damaged_file_is_called_damaged_and_compared_only_before_the_damage(trials, tmp_path, capsys):
    data = bytearray(trials["power_grid-CG-V"].read_bytes())
    data[len(data) // 2] ^= 0x10  # one flipped bit inside a compressed chunk
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    log = load_trial(bad)
    assert log.damaged and status_line(log).startswith("damaged")
    res = verify(log)
    assert res.identical and res.prefix_only, res.report()
    gap = log.gap_from_ns
    assert gap is not None and any("damaged" in n and "before" in n for n in res.notes)
    code, out, _ = run_cli(["replay", str(bad), "--verify"], capsys)
    assert code == 0 and "CRC" in out and "compared only the messages before" in out


def test_a_log_of_another_build_names_it_and_does_not_call_a_difference_damage(trials, tmp_path, capsys):
    old = "0.0.9+000000000000"
    same = copy_with(trials["power_grid-N"], tmp_path / "old.mcap", metadata={"software_version": old})
    res = verify(same)
    assert res.identical
    assert any(old in n and build_id() in n for n in res.notes), res.notes

    def change(topic, i, p):
        if topic == lf.TOPIC_ESTIMATE_POSE and i == 10:
            p["pose"]["position"]["y"] += 1e-9
        return p

    changed = copy_with(trials["power_grid-N"], tmp_path / "old2.mcap", change=change,
                        metadata={"software_version": old})
    code, out, _ = run_cli(["replay", str(changed), "--verify"], capsys)
    assert code == 1 and "DIFFERENT" in out
    note = next(line for line in out.splitlines() if "note:" in line and old in line)
    assert "made by navstudy " + old in note and "change of the software" in note and "rather than from damage" in note
    # made by this very build: the difference is in the file
    here = copy_with(trials["power_grid-N"], tmp_path / "here.mcap", change=change,
                     metadata={"software_version": build_id()})
    assert any("this very build" in n for n in verify(here).notes)


# -- counterfactual -------------------------------------------------------------------------------


def test_counterfactual_writes_a_marked_trial_and_compares(trials, tmp_path, capsys):
    src = trials["power_grid-CG-V"]
    out = tmp_path / "cf.mcap"
    code, text, _ = run_cli(["replay", str(src), "--as-condition", "N", "--out", str(out)], capsys)
    assert code == 0
    log = read_trial(out)
    assert log.complete
    assert log.metadata["condition"] == "N"
    assert log.metadata["counterfactual_of"] == hashlib.sha256(src.read_bytes()).hexdigest()
    assert log.metadata["operator"] == f"replay:{src.name}"
    assert log.metadata["pseudonym"] == "P07" and log.metadata["seed"] == "3"
    src_u = [c["u_h"] for c in read_trial(src).payloads(lf.TOPIC_OPERATOR_COMMAND)]
    assert [c["u_h"] for c in log.payloads(lf.TOPIC_OPERATOR_COMMAND)] == src_u
    assert "CG-V (logged)" in text and "N (counterfactual)" in text
    assert "mean λ_min(P⁻¹)" in text and "switches activated" in text and "completion time" in text
    assert "open loop" in text and "not a prediction" in text and "in reaction to" in text
    # the counterfactual file is itself a trial that re-simulates exactly
    assert verify(out).identical
    # never overwritten
    code, _, err = run_cli(["replay", str(src), "--as-condition", "CG-H", "--out", str(out)], capsys)
    assert code == 2 and "never overwritten" in err and err.count("\n") == 1
    assert read_trial(out).metadata["condition"] == "N"


def test_counterfactual_holds_zero_input_after_the_logged_stream(trials, tmp_path):
    cut = truncate(trials["infrastructure_monitoring-CG-H"], tmp_path / "cut.mcap", 0.5)
    n_logged = len(load_trial(cut).payloads(lf.TOPIC_OPERATOR_COMMAND))
    res = counterfactual(cut, "CG-V", tmp_path / "cf.mcap", fsync=False)
    assert res.held_steps == res.steps - n_logged > 0
    cmds = read_trial(tmp_path / "cf.mcap").payloads(lf.TOPIC_OPERATOR_COMMAND)
    assert all(c["u_h"] == [0.0, 0.0] for c in cmds[n_logged:])
    text = res.report()
    assert "u_h = 0 was held" in text and f"{res.held_steps} steps" in text
    assert "recomputed" in text  # the salvaged source has no /trial/outcome
    assert "tiles visited, real robot" in text and "tiles estimated − real" in text


def test_counterfactual_mistakes(trials, tmp_path, capsys):
    src = trials["power_grid-N"]
    with pytest.raises(TrialFileError, match="unknown condition"):
        counterfactual(src, "XX", tmp_path / "a.mcap")
    with pytest.raises(TrialFileError, match="source file itself|never overwritten"):
        counterfactual(src, "CG-V", src)
    code, _, err = run_cli(["replay", str(src), "--as-condition", "CG-V"], capsys)
    assert code == 2 and "--out" in err


# -- errors a person can act on -------------------------------------------------------------------


def test_unusable_files_are_one_line_errors(tmp_path, capsys):
    missing = tmp_path / "nope.mcap"
    junk = tmp_path / "junk.mcap"
    junk.write_text("not an mcap file\n")
    foreign = tmp_path / "foreign.mcap"
    with open(foreign, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("x", "jsonschema", b"{}")
        cid = w.register_channel("/x", "json", sid)
        w.add_message(cid, log_time=0, data=b"{}", publish_time=0)
        w.finish()
    for path, needle in [(missing, "no trial log"), (junk, "not an MCAP file"), (foreign, "navstudy trial metadata"),
                         (tmp_path, "directory")]:
        for argv in (["replay", str(path)], ["replay", str(path), "--verify"], ["inspect", str(path)]):
            code, out, err = run_cli(argv, capsys)
            assert code == 2, (argv, err)
            assert needle in err and err.count("\n") == 1 and "Traceback" not in err, (argv, err)


def test_register_adds_both_commands():
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    replay_cli.register(sub)
    a = parser.parse_args(["replay", "x.mcap", "--verify"])
    assert a.func is replay_cli.cmd_replay and a.verify
    b = parser.parse_args(["inspect", "x.mcap", "--json"])
    assert b.func is replay_cli.cmd_inspect and b.json


# -- watching -------------------------------------------------------------------------------------


def _embedded(html: str) -> dict:
    m = re.search(r'<script type="application/json" id="trial-data">(.*?)</script>', html, re.S)
    assert m, "no embedded data"
    return json.loads(m.group(1))


def test_html_player_is_self_contained(trials, tmp_path, capsys, monkeypatch):
    src = shutil.copy(trials["power_grid-CG-V"], tmp_path / "t.mcap")
    opened = []
    monkeypatch.setattr("webbrowser.open", lambda url: opened.append(url) or True)
    code, out, _ = run_cli(["replay", str(src), "--open"], capsys)
    assert code == 0
    html_path = tmp_path / "t.html"
    assert html_path.exists() and str(html_path) in out and opened == [html_path.resolve().as_uri()]
    html = html_path.read_text(encoding="utf-8")
    assert html.startswith("<!DOCTYPE html>")
    # nothing loaded from anywhere: no src= / href= / url( / @import, no http(s) URL outside the data
    assert not re.search(r"\b(src|href)\s*=", html, re.I)
    assert "url(" not in html and "@import" not in html
    assert not re.search(r"https?://", html)
    for ident in ("play", "speed", "scrub", "real", "scene", "plot", "clock"):
        assert f'id="{ident}"' in html, ident
    assert '<input id="scrub" type="range"' in html and '<select id="speed">' in html
    data = _embedded(html)
    fr = data["frames"]
    n = len(fr["t"])
    assert n == data["meta"]["steps"] == int(LIMIT / 0.05)
    assert len(fr["est"]) == len(fr["tru"]) == 3 * n and len(fr["usr"]) == 2 * n and len(fr["lam"]) == n
    assert fr["arrow"] is not None and len(fr["arrow"]) == 2 * n  # CG-V shows the arrow
    assert data["switches"] and len(data["switches"]["pos"]) == 4 and data["tiles"] is None
    assert data["path"]["t"] and len(data["markers"]) == 4
    assert data["meta"]["notice"] == ""


def test_player_data_for_monitoring_and_downsampling(trials):
    d = player_data(trials["infrastructure_monitoring-CG-H"], max_frames=40)
    assert len(d["frames"]["t"]) <= 41 and d["meta"]["stride"] == 4
    assert d["frames"]["arrow"] is None and d["frames"]["force"] is not None  # CG-H: a force, no arrow
    assert d["tiles"] and len(d["tiles"]["pos"]) == 100
    est = {i for i, _ in d["tiles"]["est"]}
    log = read_trial(trials["infrastructure_monitoring-CG-H"])
    shown = {e["index"] for e in log.payloads(lf.TOPIC_TASK_EVENTS) if e["kind"] == "tile_visited"
             and e["by"] == "estimated"}
    assert est == shown
    real_lines = [ln for ln in d["log"] if ln[3]]
    assert real_lines and all(ln[2].endswith("by the real robot") and "tile" in ln[2] for ln in real_lines)


def test_html_size_stays_small_for_a_400_s_trial(trials, tmp_path):
    # per simulated second, extrapolated to 400 s (the measured 400 s file is ~1.4 MB)
    p = write_html(trials["infrastructure_monitoring-CG-N"], tmp_path / "m.html")
    per_s = p.stat().st_size / LIMIT
    assert per_s * 400 < 3e6, per_s


def test_salvaged_file_plays_with_a_notice(trials, tmp_path, capsys):
    cut = truncate(trials["power_grid-CG-V"], tmp_path / "cut.mcap")
    code, out, err = run_cli(["replay", str(cut), "--html", str(tmp_path / "p.html")], capsys)
    assert code == 0 and "salvaged" in err
    data = _embedded((tmp_path / "p.html").read_text(encoding="utf-8"))
    assert "salvaged" in data["meta"]["notice"]
    assert 0 < data["meta"]["steps"] < int(LIMIT / 0.05)


def test_the_title_is_escaped_and_nothing_inlined_can_close_its_element(trials):
    from experiment.replay.player import player_html

    d = player_data(trials["power_grid-N"], max_frames=20)
    d["meta"]["pseudonym"] = "<b>P&Q</b>"
    d["log"].append([1.0, 2, "</script><!-- x", 0])
    html = player_html(d)
    assert "<title>navstudy replay — &lt;b&gt;P&amp;Q&lt;/b&gt; · power_grid" in html
    assert html.count("</script>") == 2 and "<!--" not in html  # the data's own text is JSON-escaped
    assert _embedded(html)["log"][-1][2] == "</script><!-- x" and _embedded(html)["meta"]["pseudonym"] == "<b>P&Q</b>"


def test_progress_of_a_resimulation_only_on_a_terminal(monkeypatch):
    import io

    with replay_cli._progress("re-simulating x") as cb:
        assert cb is None  # pytest's stderr is not a terminal: nothing is drawn

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    term = Terminal()
    monkeypatch.setattr("sys.stderr", term)
    with replay_cli._progress("re-simulating x") as cb:
        for t in (0.0, 10.0, 20.0):
            cb(t, 40.0)
    text = term.getvalue()
    assert text.startswith("\rre-simulating x:   0.0 / 40 s simulated |")  # drawn at once (then at most 10 Hz)
    assert text.split("\r")[-2].strip() == "" and text.endswith("\r")  # and cleared at the end


def _chromium():
    return shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


@pytest.mark.skipif(_chromium() is None, reason="no chromium on this machine (apt-get install chromium) to load it")
def test_html_player_runs_in_a_headless_browser(trials, tmp_path):
    p = write_html(trials["infrastructure_monitoring-CG-H"], tmp_path / "m.html")
    with tempfile.TemporaryDirectory() as profile:
        r = subprocess.run(
            [_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
             "--disable-component-update", "--disable-sync", "--no-first-run", f"--user-data-dir={profile}",
             "--virtual-time-budget=3000", "--dump-dom", p.resolve().as_uri() + "#t=5&real=1"],
            capture_output=True, text=True, timeout=60)
    dom = r.stdout
    assert 'data-ready="1"' in dom, (r.returncode, r.stderr[-2000:])
    assert f'data-frames="{int(LIMIT / 0.05)}"' in dom
    errors = re.search(r'<div id="errors">(.*?)</div>', dom, re.S).group(1)
    assert errors.strip() == ""
    assert "5.00 / 8.00 s" in dom  # the clock honours #t=5


def test_gif_export(trials, tmp_path, capsys, monkeypatch):
    from PIL import Image

    out = tmp_path / "a.gif"
    code, text, _ = run_cli(["replay", str(trials["power_grid-CG-V"]), "--gif", str(out), "--gif-frames", "6"], capsys)
    assert code == 0 and out.exists() and "a.gif" in text
    assert not (trials["power_grid-CG-V"].with_suffix(".html")).exists()  # --gif alone: only the GIF
    with Image.open(out) as im:
        assert 1 <= im.n_frames <= 6 and im.format == "GIF"
    monkeypatch.setattr("experiment.replay.player.GIF_MAX_FRAMES", 4)
    gif = write_gif(trials["infrastructure_monitoring-CG-H"], tmp_path / "b.gif", frames=10_000)
    with Image.open(gif) as im:
        assert 1 <= im.n_frames <= 4

