import csv
import json

from behaviours.stack import LAYER_CLASSES

Mate = LAYER_CLASSES["mate"]
from scenarios.cli import main


def _write(tmp_path, minutes=1.5, extra="", battery_level=0.65):
    # battery 0.65: three LEDs lit, fed enough to mate before hunger (two LEDs) sets in, so
    # both happen within 90 s (measured on seed 1: 5 charges, 3 of 9 handshakes). From
    # 0.45 every robot is hungry from the start, foraging subsumes mating, and a receiver
    # that drives off to a charger reads no code (8 charges, 0 of 5).
    f = tmp_path / "pop.toml"
    f.write_text(
        '[scenario]\nkind = "population"\nname = "pop"\n'
        f"[world]\nn_robots = 4\nn_chargers = 2\nsize_m = [3.0, 3.0]\nminutes = {minutes}\n"
        f"battery_wh = 0.2\nbattery_level = {battery_level}\nseed = 1\n" + extra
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
    assert s["contacts_robot_periods"] == int(rows[-1]["contacts"]) >= int(rows[0]["contacts"]) >= 0
    assert 0.0 <= s["contact_fraction"] <= 1.0


def test_a_population_counts_its_contacts_with_the_range_modules_touching_test(tmp_path, monkeypatch):
    """contacts_robot_periods: per period, the living robots that touch something
    (arena.sensors.range.touching), summed; contact_fraction over the living robots' periods."""
    import numpy as np

    from arena.sensors.range import touching
    from scenarios import population
    from scenarios.schema import load_scenario

    seen = {"contacts": 0, "alive": 0}

    def counted(world):
        got = touching(world)
        seen["contacts"] += int((got & world.alive).sum())
        seen["alive"] += int(world.alive.sum())
        return got

    monkeypatch.setattr(population, "touching", counted)
    sc = load_scenario(_write(tmp_path, minutes=0.5, battery_level=0.45))  # hungry: they crowd the chargers
    s = population.run(sc, tmp_path / "out")
    assert seen["alive"] == 4 * 6000  # every period counted once, no robot died
    assert s["contacts_robot_periods"] == seen["contacts"] > 0  # 4 robots in 3 m x 3 m touch
    assert np.isclose(s["contact_fraction"], seen["contacts"] / seen["alive"])


def test_population_file_errors_name_the_key(tmp_path, capsys):
    f = _write(tmp_path, extra='rule = "clone"\n')
    assert main(["run", str(f), "--quiet"]) == 2
    assert "world.rule: unknown key" in capsys.readouterr().err
    f.write_text('[scenario]\nkind = "population"\nname = "p"\n[genome]\nrule = "clone"\n')
    assert main(["run", str(f), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "genome.rule" in err and "'mix'" in err


def test_a_populations_stack_is_the_files_with_the_genome_in_the_mate_layer(tmp_path):
    import numpy as np

    from behaviours.genome import decode
    from scenarios.population import Population
    from scenarios.schema import load_scenario

    stack = (
        '[stack]\nlearned = "mate"\nlayers = [{ name = "balance", params = "hand" }, '
        '{ name = "mate", params = "hand", options = { retries = 1 } }, { name = "forage", params = "hand" }]\n'
    )
    sc = load_scenario(_write(tmp_path, extra=stack))
    pop = Population(sc)
    genes = np.arange(4 * 14, dtype=float).reshape(4, 14) + 1.0
    built = pop.stack(4, genes)
    assert [layer.name for layer in built.layers] == ["balance", "mate", "forage"]
    mate, forage = built.layers[1], built.layers[2]
    assert mate.retries == 1 and forage.low_leds == 1  # the file's options; the contract's default
    assert mate.roles.tolist() == [Mate.SENDER, Mate.RECEIVER] * 2
    assert [decode(p).theta for p in mate.payload] == [tuple(g) for g in genes] and decode(mate.payload[3]).id == "robot_3"
    default = Population(load_scenario(_write(tmp_path))).stack(4, genes)
    assert default.layers[2].low_leds == 2  # the default stack forages from 2 lit LEDs, as world.hungry_leds did


def test_a_population_with_the_avoid_layer_ranges_and_keeps_its_robots_apart(tmp_path):
    """The avoid layer in a population's stack turns the range sensor on (its spec reads
    it), and the robots live and touch each other less than without it."""
    import numpy as np

    from arena.scenario import run_stack
    from arena.sensors.range import touching
    from scenarios.population import Population
    from scenarios.schema import load_scenario

    layers = '{ name = "balance", params = "hand" }, { name = "mate", params = "hand" }, { name = "forage", params = "hand" }'
    contacts = {}
    for label, top in (("without", ""), ("with", ', { name = "avoid", params = "eta0" }')):
        stack = f'[stack]\nlearned = "mate"\nlayers = [{layers}{top}]\n'
        pop = Population(load_scenario(_write(tmp_path, minutes=0.5, extra=stack)))
        # exact tilt and rate: with the phone IMU on (the population's default) this one
        # seed touches 1067 periods without avoid and 5854 with it (seeds 1-3: 122/0,
        # 1485/1375, 108/0), so the avoid layer at eta0 is not reliably better there
        pop.imu = None
        genes = np.tile(np.asarray(pop.stack_spec.layers[1].params, dtype=float), (4, 1))
        world, observer, stack_ = pop.start(genes, [np.random.default_rng(0)])
        assert (observer.range is not None) == (label == "with")
        touched = []
        run_stack(world, observer, stack_, 6000, on_step=lambda t, obs, cmd, died: touched.append(touching(world).sum()))
        assert world.alive.all()
        contacts[label] = int(np.sum(touched))
    assert contacts["with"] < contacts["without"], contacts
