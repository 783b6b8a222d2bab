"""Hostile protocol and study files: each is refused with one message naming the file, the key and what
was expected, before anything is written (no trial file, no registry). The protocol's own unit tests are
tests/test_protocol.py and tests/participants/test_study.py; this is the command-line outcome."""

from __future__ import annotations

import pytest
from hostilekit import PROTOCOLS, changed, refused, short_protocol

PG = short_protocol("power_grid", 3.0)
SWITCH_LIST = "switches = [" + ", ".join("[0.5, 0.5]" for _ in range(5000)) + "]"

# (id, protocol text, what the message must say)
PROTOCOL_CASES = [
    ("bad-type", changed(PG, "control_points =", 'control_points = "twelve"'),
     ["path.control_points: must be an integer, got 'twelve'"]),
    ("bool-for-number", changed(PG, "control_hz =", "control_hz = true"), ["rates.control_hz: must be a number"]),
    ("nan", changed(PG, "control_hz =", "control_hz = nan"),
     ["rates.control_hz: must be a finite number (not nan or inf), got nan"]),
    ("inf", changed(PG, "time_limit_s =", "time_limit_s = inf"),
     ["protocol.time_limit_s: must be a finite number (not nan or inf), got inf"]),
    ("minus-inf", changed(PG, "mu =", "mu = -inf"), ["controller.mu: must be a finite number"]),
    ("negative-time", changed(PG, "time_limit_s =", "time_limit_s = -5.0"),
     ["protocol.time_limit_s: must be > 0, got -5"]),
    ("mu-out-of-range", changed(PG, "mu =", "mu = 0.5"), ["controller.mu: must be < -1, got 0.5"]),
    ("negative-variance", changed(PG, "measurement_variance =", "measurement_variance = -1.0"),
     ["world.measurement_variance: must be ≥"]),
    ("absurd-control-points", changed(PG, "control_points =", "control_points = 100000000"),
     ["path.control_points: must be ≤ 100, got 100000000"]),
    ("absurd-samples", changed(PG, "samples =", "samples = 1000000"), ["path.samples: must be ≤ 1024, got 1000000"]),
    ("absurd-rate", changed(PG, "control_hz =", "control_hz = 1e9"), ["rates.control_hz: must be ≤ 1000"]),
    ("absurd-steps", changed(changed(PG, "control_hz =", "control_hz = 1000.0"), "time_limit_s =",
                             "time_limit_s = 3600.0"), ["protocol.time_limit_s: must be ≤ 200 s", "200000 control"]),
    ("absurd-list", changed(PG, "switches =", SWITCH_LIST),
     ["power_grid.switches: must have at most 100 items (a resource bound)"]),
    ("unknown-key", PG.replace("[power_grid]", "[power_grid]\nbogus_key = 1"),
     ["power_grid.bogus_key: unknown key; the keys of [power_grid] are"]),
    ("unknown-section", PG + "\n[extras]\nx = 1\n", ["[extras]: unknown section; the sections are"]),
    ("missing-section", PG.replace("[path]", "[path_typo]"),
     ["[path_typo]: unknown section", "[path]: missing section"]),
    ("missing-key", changed(PG, "scenario =", None), ["protocol.scenario: missing"]),
    ("d1-above-d2", changed(PG, "weight_full_below =", "weight_full_below = 3.0"), ["world.weight_full_below"]),
    ("not-toml", "this is not = = toml\n", ["not valid TOML"]),
    ("duplicate-key", PG.replace("[rates]\n", "[rates]\ncontrol_hz = 20.0\n", 1), ["not valid TOML"]),
    ("deeply-nested", "x = " + "[" * 100_000 + "]" * 100_000 + "\n", ["not valid TOML"]),
    ("empty", "", ["[protocol]: missing section", "[world]: missing section"]),
    ("huge-file", PG + "# " + "x" * 1_100_000 + "\n", ["a protocol has at most 1000000"]),
]


@pytest.mark.parametrize(("text", "needles"), [c[1:] for c in PROTOCOL_CASES], ids=[c[0] for c in PROTOCOL_CASES])
def test_a_bad_protocol_is_refused_before_a_trial_runs(cli, tmp_path, text, needles):
    proto = tmp_path / "bad.toml"
    proto.write_text(text)
    out = tmp_path / "out"
    o = cli("trial", "--scenario", "power_grid", "--condition", "N", "--protocol", proto, "--out", out)
    message = refused(o, *needles)
    assert all(line.startswith((f"navstudy trial: error: {proto}", str(proto))) for line in message.splitlines())
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.parametrize(
    ("make", "needles"),
    [
        (lambda p: p.write_bytes(bytes(range(256)) * 8), ["cannot be read", "utf-8"]),
        (lambda p: p.mkdir(), ["cannot be read"]),
        (lambda p: None, ["no such protocol file"]),
    ],
    ids=["binary", "a-folder", "missing"],
)
def test_a_protocol_that_is_not_a_text_file_is_refused(cli, tmp_path, make, needles):
    proto = tmp_path / "bad.toml"
    make(proto)
    refused(cli("trial", "--scenario", "power_grid", "--condition", "N", "--protocol", proto, "--out", tmp_path / "o"),
            str(proto), *needles)


def test_a_protocol_of_the_other_scenario_is_refused(cli, tmp_path):
    proto = tmp_path / "pg.toml"
    proto.write_text(PG)
    o = cli("trial", "--scenario", "infrastructure_monitoring", "--condition", "N", "--protocol", proto,
            "--out", tmp_path / "o")
    refused(o, f"{proto} is a power_grid protocol, not infrastructure_monitoring")


# ----------------------------------------------------------------------------------------- study files

STUDY = (PROTOCOLS / "study.toml").read_text()

STUDY_CASES = [
    ("bad-type", changed(STUDY, "participants =", 'participants = "ten"'),
     ["key 'study.participants': value 'ten' is not valid; expected a whole number from 1 to 100000"]),
    ("nan", changed(STUDY, "participants =", "participants = nan"), ["key 'study.participants': value nan"]),
    ("inf-break", changed(STUDY, "between_trials_s =", "between_trials_s = inf"),
     ["key 'breaks.between_trials_s': value inf is not valid; expected a number ≥ 0"]),
    ("negative-break", changed(STUDY, "between_trials_s =", "between_trials_s = -60"),
     ["key 'breaks.between_trials_s': value -60 is not valid"]),
    ("absurd-participants", changed(STUDY, "participants =", "participants = 1000000000"),
     ["key 'study.participants': value 1000000000 is not valid; expected a whole number from 1 to 100000"]),
    ("negative-seed", changed(STUDY, "seed =", "seed = -1"), ["key 'study.seed': value -1 is not valid"]),
    ("huge-seed", changed(STUDY, "seed =", "seed = 99999999999999999999"),
     ["expected a whole number from 0 to 9223372036854775807"]),
    ("unknown-table", STUDY + "\n[extra]\nfoo = 1\n", ["unknown key 'extra'", "expected one of: study, breaks"]),
    ("unknown-condition", STUDY.replace('conditions = ["N", "CG-N", "CG-V", "CG-H"]',
                                        'conditions = ["N", "CG-N", "CG-V", "XX"]'),
     ["expected one of the conditions"]),
    ("duplicate-condition", STUDY.replace('conditions = ["N", "CG-N", "CG-V", "CG-H"]',
                                          'conditions = ["N", "N", "CG-V", "CG-H"]'), ["lists N more than once"]),
    ("bad-choice", changed(STUDY, "counterbalancing =", 'counterbalancing = "magic"'),
     ["key 'study.counterbalancing': value 'magic' is not valid; expected one of 'williams', 'random'"]),
    ("bad-scale", changed(STUDY, "scale_max =", "scale_max = -3"), ["key 'questionnaire.scale_max': value -3"]),
    ("wrong-scenario-kind",
     STUDY.replace('protocol = "power_grid.toml"', 'protocol = "infrastructure_monitoring.toml"'),
     ["key 'scenarios[0].protocol' (scenario 'power_grid'):", "is a protocol of scenario 'infrastructure_monitoring', "
      "not 'power_grid'"]),
    ("protocol-missing", STUDY.replace('protocol = "power_grid.toml"', 'protocol = "nosuch.toml"'),
     ["key 'scenarios[0].protocol' (scenario 'power_grid'):", "nosuch.toml does not exist"]),
    ("protocol-not-toml", STUDY.replace('protocol = "power_grid.toml"', 'protocol = "notes.txt"'),
     ["key 'scenarios[0].protocol' (scenario 'power_grid'):", "notes.txt is not valid TOML"]),
    ("misspelt-table", STUDY.replace("[study]", "[studdy]"), ["unknown key 'studdy'", "expected one of: study"]),
    ("not-toml", "not = = toml", ["is not valid TOML"]),
    ("empty", "", ["missing table [study]"]),
]


def _study_folder(tmp_path, text: str):
    folder = tmp_path / "protocols"
    folder.mkdir()
    for name in ("power_grid.toml", "infrastructure_monitoring.toml"):
        (folder / name).write_text((PROTOCOLS / name).read_text())
    (folder / "notes.txt").write_text("name,age\nAnna,31\n")
    study = folder / "study.toml"
    study.write_text(text)
    return study


@pytest.mark.parametrize(("text", "needles"), [c[1:] for c in STUDY_CASES], ids=[c[0] for c in STUDY_CASES])
def test_a_bad_study_file_is_refused_by_plan(cli, tmp_path, text, needles):
    study = _study_folder(tmp_path, text)
    refused(cli("plan", tmp_path / "DATA", "--protocol", study), f"{study}:", *needles)
    assert not (tmp_path / "DATA").exists()


@pytest.mark.parametrize("command", [["participants", "add"], ["session", "P01"]], ids=["participants-add", "session"])
def test_a_study_file_pointing_a_scenario_at_the_wrong_protocol_creates_nothing(cli, tmp_path, command):
    study = _study_folder(tmp_path, STUDY.replace('protocol = "power_grid.toml"',
                                                  'protocol = "infrastructure_monitoring.toml"'))
    data = tmp_path / "DATA"
    refused(cli(*command, "--data", data, "--protocol", study), "is a protocol of scenario 'infrastructure_monitoring'")
    assert not (data / "registry.sqlite").exists()


@pytest.mark.parametrize(
    ("make", "needles"),
    [
        (lambda p: p.write_bytes(bytes(range(256)) * 8), ["is not UTF-8 text"]),
        (lambda p: p.mkdir(), ["cannot be read"]),
        (lambda p: None, ["no such file"]),
    ],
    ids=["binary", "a-folder", "missing"],
)
def test_a_study_file_that_is_not_a_text_file_is_refused(cli, tmp_path, make, needles):
    study = tmp_path / "study.toml"
    make(study)
    refused(cli("plan", tmp_path / "DATA", "--protocol", study), str(study), *needles)
