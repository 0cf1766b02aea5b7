import csv
import json
import subprocess
import sys

import pytest

from scenarios import run
from scenarios.ch2 import CSV_COLUMNS

SMALL = """
[scenario]
kind = "ch2"
name = "small"

[protocol]
substeps = 20

[sweep]
controllers = ["energy_pumping", "square-", "sine+"]
t_max_nm = [0.04, 0.08, 0.12]
k_n_per_m = [500.0, 2000.0, 4000.0]
f_hz = [5.0, 7.0]
"""


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_example_scenario_writes_its_outputs(tmp_path):
    summary = run("ch2_example", tmp_path, workers=1)
    rows = _rows(tmp_path / "sweep.csv")
    assert tuple(rows[0].keys()) == CSV_COLUMNS
    assert len(rows) == 1 and rows[0]["controller"] == "sine-" and float(rows[0]["f_hz"]) == 9.0
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk == summary
    ex = summary["example"]
    assert ex["settling_time_s"] == float(rows[0]["settling_time_s"])
    assert (ex["settling_time_s"] < 7.0) == ex["success"]
    assert (tmp_path / "trajectory.png").stat().st_size > 10_000
    traj = _rows(tmp_path / "trajectory.csv")
    assert len(traj) == 1001 and float(traj[0]["theta_deg"]) == pytest.approx(60.0)
    assert json.loads((tmp_path / "scenario.json").read_text())["sweep"]["f_hz"] == [9.0]


def test_workers_give_identical_results(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    run(str(path), tmp_path / "one", workers=1)
    run(str(path), tmp_path / "two", workers=2)
    one = (tmp_path / "one" / "sweep.csv").read_bytes()
    assert one == (tmp_path / "two" / "sweep.csv").read_bytes()
    rows = _rows(tmp_path / "one" / "sweep.csv")
    from scenarios import load_scenario

    assert load_scenario(path).sweep.n_trials == len(rows)
    assert len(rows) == 9 + 2 * 9 * 2  # energy pumping has no frequency axis
    assert {r["f_hz"] for r in rows if r["controller"] == "energy_pumping"} == {""}
    for r in rows:  # settling time is the duration exactly when the trial failed
        assert (float(r["settling_time_s"]) == 10.0) == (r["success"] == "0")
    assert (tmp_path / "one" / "sine+_t_max_k_5.png").exists()
    assert (tmp_path / "one" / "energy_pumping_t_max_k.png").exists()


def test_command_line_entry_point_runs(tmp_path):
    out = tmp_path / "cli"
    proc = subprocess.run(
        [sys.executable, "-m", "scenarios", "run", "ch2_example", "--out", str(out), "--workers", "1"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["scenario"] == "ch2_example"
    assert "trial" in proc.stderr  # the progress bar


@pytest.mark.slow
def test_bumper_halves_the_torque_needed_to_stand_up(tmp_path):
    """The thesis's central chapter-2 claim, read from the two sweeps' sweep.csv."""
    run("ch2_lqr_torque", tmp_path / "lqr", workers=2)
    run("ch2_torque_spring", tmp_path / "spring", workers=2)
    lqr_ok = [float(r["t_max_nm"]) for r in _rows(tmp_path / "lqr" / "sweep.csv") if r["success"] == "1"]
    spring_ok = [float(r["t_max_nm"]) for r in _rows(tmp_path / "spring" / "sweep.csv") if r["success"] == "1"]
    lqr_min, spring_min = min(lqr_ok), min(spring_ok)
    assert 0.05 < lqr_min < 0.65  # LQR alone needs real torque (thesis: 0.18 Nm)
    assert spring_min <= 0.5 * lqr_min
    # every destabilizer works somewhere on the grid
    rows = _rows(tmp_path / "spring" / "sweep.csv")
    for c in ("energy_pumping", "square-", "sine-"):
        assert any(r["success"] == "1" for r in rows if r["controller"] == c)
