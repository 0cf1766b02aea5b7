import csv
import json

from scenarios.cli import main


def _write(tmp_path, minutes=1.5, extra=""):
    f = tmp_path / "pop.toml"
    f.write_text(
        '[scenario]\nkind = "population"\nname = "pop"\n'
        f"[world]\nn_robots = 4\nn_chargers = 2\nsize_m = [3.0, 3.0]\nminutes = {minutes}\n"
        "battery_wh = 0.2\nbattery_level = 0.45\nseed = 1\n" + extra
    )
    return f


def test_a_population_forages_and_mates(tmp_path):
    out = tmp_path / "out"
    assert main(["run", str(_write(tmp_path)), "--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    events = list(csv.DictReader((out / "events.csv").open()))
    assert len(rows) == 90 and rows[-1]["t_s"] == "90.0"
    assert s["charges"] >= 1 and any(e["event"] == "charge" for e in events)
    assert s["handshakes_attempted"] >= s["handshakes_completed"] >= 1
    matings = [e for e in events if e["event"] == "mating"]
    assert len(matings) == s["handshakes_completed"] and all(int(e["partner"]) >= 0 for e in matings)
    assert (out / "population.png").exists()


def test_population_file_errors_name_the_key(tmp_path, capsys):
    f = _write(tmp_path, extra='rule = "clone"\n')
    assert main(["run", str(f), "--quiet"]) == 2
    assert "world.rule: unknown key" in capsys.readouterr().err
    f.write_text('[scenario]\nkind = "population"\nname = "p"\n[genome]\nrule = "clone"\n')
    assert main(["run", str(f), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "genome.rule" in err and "'mix'" in err
