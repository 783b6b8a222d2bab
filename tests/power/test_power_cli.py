"""``navstudy power`` (from a pilot's data folder and --simulate) and ``navstudy sweep`` end to end."""

import json
from pathlib import Path

import pandas as pd
import pytest
from powerkit import navstudy, short_study, thread_engine

from analysis.report.power_results import power_file, read_power
from experiment.app import power_commands
from experiment.app.cli import main


@pytest.fixture
def in_process(monkeypatch, tmp_path: Path):
    """The commands' engine as two threads of this process (a LocalCluster of processes costs seconds)."""
    monkeypatch.setattr(power_commands, "_engine", lambda args: thread_engine(args.cache or tmp_path / "cache"))


def test_simulate_writes_the_table_the_files_and_reuses_the_pool(tmp_path: Path, in_process, capsys):
    study = short_study(tmp_path / "protocols", (3.0, 3.0))
    out = tmp_path / "out"
    argv = ["power", "--simulate", "--protocol", str(study), "--pool", "4", "--n", "3,4", "--studies", "3",
            "--out", str(out), "--cache", str(tmp_path / "cache"), "--band", "beta"]
    assert navstudy(argv) == 0
    cap = capsys.readouterr()
    assert "pool: 4 participants × 8 trials — 32 run, 0 from the cache" in cap.err
    assert "N=3" in cap.out and "N for 0.8" in cap.out
    assert "power_grid / lambda_min_info_mean: rm-ANOVA" in cap.out
    doc = json.loads((out / "power.json").read_text())
    assert read_power(out) == doc  # what the report reads: valid against power.schema.json
    assert doc["kind"] == "simulation" and doc["sizes"] == [3, 4] and doc["source"]["band"] == "beta"
    anova = [e for e in doc["effects"] if e["test"] == "anova"]
    assert {(e["scenario"], e["metric"]) for e in anova} >= {("power_grid", "lambda_min_info_mean"),
                                                            ("infrastructure_monitoring", "tile_difference")}
    for e in doc["effects"]:
        for point in e["monte_carlo"]["curve"]:
            assert point["studies"] == 3 and point["lo"] <= point["power"] <= point["hi"]
    csv = pd.read_csv(out / "power.csv")
    assert set(csv["n"]) == {3, 4} and len(csv) == 2 * len(doc["effects"])
    for name in ("power_curve.png", "power_curve.svg", "power_pairs.png", "power_pairs.svg"):
        assert (out / name).stat().st_size > 1000
    assert navstudy(argv + ["--studies", "4"]) == 0  # more studies: the pool comes from the cache
    assert "32 from the cache" in capsys.readouterr().err


def test_power_from_a_pilot_data_folder(tmp_path: Path, capsys):
    study = short_study(tmp_path / "protocols", (4.0, 4.0))
    data = tmp_path / "data"
    for _ in range(3):
        assert main(["participants", "add", "--data", str(data), "--protocol", str(study), "--simulated"]) == 0
    for who in ("P01", "P02", "P03"):
        assert main(["session", who, "--data", str(data), "--protocol", str(study)]) == 0
    capsys.readouterr()
    assert navstudy(["power", str(data), "--target", "0.9", "--n", "6,10"]) == 0
    out = capsys.readouterr().out
    assert "SIMULATED PARTICIPANTS" in out and "N for 0.9" in out
    doc = json.loads((data / "power" / "power.json").read_text())
    assert read_power(power_file(data)) == doc
    assert doc["kind"] == "pilot" and doc["source"]["n_participants"] == 3 and doc["target"] == 0.9
    lam = next(e for e in doc["effects"] if (e["scenario"], e["metric"], e["test"]) ==
               ("power_grid", "lambda_min_info_mean", "anova"))
    obs = lam["observed"]
    assert obs["n"] == 3 and obs["k"] == 4 and 0 < obs["partial_eta_sq"] < 1 and 0 < obs["epsilon"] <= 1
    assert lam["analytic"]["curve"]["3"] == pytest.approx(lam["analytic"]["power_at_n"])
    need = lam["analytic"]["n_for_target"]
    if need is not None:
        assert lam["analytic"]["curve"][str(need)] >= 0.9 > lam["analytic"]["curve"][str(need - 1)]
    rated = [e for e in doc["effects"] if e["metric"] == "perceived_effectiveness"]
    assert rated and all("no questionnaire ratings" in e["error"] for e in rated), [e.get("error") for e in rated]
    assert (data / "power" / "power_curve.png").exists()


def test_mistakes_are_one_message(tmp_path: Path, capsys):
    assert navstudy(["power"]) == 2
    assert "give a data folder, or --simulate" in capsys.readouterr().out
    assert navstudy(["power", str(tmp_path), "--simulate"]) == 2
    assert "not both" in capsys.readouterr().out
    study = short_study(tmp_path / "protocols")
    assert navstudy(["power", "--simulate", "--protocol", str(study), "--pool", "5", "--n", "6"]) == 2
    assert "larger than the pool" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        navstudy(["power", "--simulate", "--n", "2,4"])
    assert "at least 3 participants" in capsys.readouterr().err
    assert navstudy(["power", str(tmp_path / "nothing")]) == 2


def test_sweep_gives_effect_sizes_and_power_per_variant(tmp_path: Path, in_process, capsys):
    study = short_study(tmp_path / "protocols", (3.0, 3.0))
    out = tmp_path / "sweep"
    assert navstudy(["sweep", "--set", "controller.mu=-10,-50", "--set", "power_grid:world.marker_distance=2.0",
                     "--protocol", str(study), "--pool", "3", "--n", "3", "--studies", "2", "--out", str(out),
                     "--cache", str(tmp_path / "cache")]) == 0
    cap = capsys.readouterr()
    assert "controller.mu=-10, power_grid:world.marker_distance=2.0" in cap.out
    assert "controller.mu=-50, power_grid:world.marker_distance=2.0" in cap.out
    docs = json.loads((out / "sweep.json").read_text())
    assert [d["settings"]["controller.mu"] for d in docs] == [-10, -50]
    keys = [d["power"]["source"]["pool"]["key"] for d in docs]
    assert keys[0] != keys[1]  # another protocol, another pool
    assert set(pd.read_csv(out / "sweep.csv")["variant"]) == {d["variant"] for d in docs}
