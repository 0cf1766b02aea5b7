"""The layer contract (behaviours.contract) and the layer files (behaviours.layers): one
pure-Python file per layer, its spec and its law written once, that the numpy host, the
bundle format and the phone runtime read; the CPG of eq. (3.14) and the hunger rule
written once for floats and arrays."""

import math
import subprocess
import sys

import numpy as np
import pytest

from behaviours.contract import CPG, hungry
from behaviours.layers import LAYERS, spec
from behaviours.standup import CPGOscillator


@pytest.mark.parametrize("modules", ["behaviours.contract", "behaviours.layers", "behaviours.contract, hw.runtime"])
def test_the_contract_and_the_runtime_import_without_numpy(modules):
    code = f"import sys, {modules}; print(sorted(m for m in ('numpy', 'casadi', 'cv2') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_the_registry_is_ordered_by_priority_and_every_layer_is_implemented():
    from behaviours.layers import LAWS
    from behaviours.stack import LAYER_CLASSES, BatchLayer
    from hw.runtime import TWINS, Twin

    # hunger subsumes mating; avoiding a collision subsumes the goals (only while something is near)
    assert list(LAYERS) == ["balance", "approach", "mate", "forage", "avoid"]
    assert [name for name, s in LAYERS.items() if s.survival] == ["balance"]
    assert set(LAYER_CLASSES) == set(TWINS) == set(LAYERS)
    for name, s in LAYERS.items():
        assert LAYER_CLASSES[name].spec is s and TWINS[name].spec is s and s.name == name and LAWS[name].spec is s
        # the law's own methods come before its host's: one law, two hosts
        assert LAYER_CLASSES[name].__mro__[1] is LAWS[name] is TWINS[name].__mro__[1]
        assert issubclass(LAYER_CLASSES[name], BatchLayer) and issubclass(TWINS[name], Twin)
        assert LAYER_CLASSES[name].law is LAWS[name].law is TWINS[name].law
    with pytest.raises(TypeError):
        LAYERS["fly"] = LAYERS["balance"]  # read-only


def test_the_specs_keep_the_thesis_values():
    """eta0 and sigma0 of thesis §3.4.3 and §4 (mating starts from foraging's first stage),
    the parameter names the bundles and genomes carry, and the reference scales
    max(|eta0|, sigma0)."""
    bal, app, mate, forage = (LAYERS[n] for n in ("balance", "approach", "mate", "forage"))
    assert bal.names == ("k_th", "k_thd", "k_phid", "omega", "beta") and bal.eta0 == (0.0,) * 5
    assert bal.sigma0 == bal.scales == (100.0, 200.0, 20.0, 20.0, 20.0)
    assert app.eta0 == (250, 1000, -9, 250, 1000, -9, 200, 200, 0, 0, 0, 0, -6, 17)
    assert app.sigma0 == (50, 50, 10, 50, 50, 10, 500, 500, 2000, 100, 2000, 100, 10, 10)
    assert app.scales == (250, 1000, 10, 250, 1000, 10, 500, 500, 2000, 100, 2000, 100, 10, 17)
    assert forage.eta0 == mate.eta0 == (290, 955, 4, 226, 1096, 9, 204, 189, -2000, 0, 2000, 0, -16, 38)
    assert forage.sigma0 == mate.sigma0 == (50, 100, 10, 50, 100, 10, 50, 50, 500, 100, 500, 100, 10, 10)
    assert forage.scales == (290, 955, 10, 226, 1096, 10, 204, 189, 2000, 100, 2000, 100, 16, 38)
    assert app.names == mate.names == (
        "k_th_L", "k_thd_L", "k_phid_L", "k_th_R", "k_thd_R", "k_phid_R", "ref_L", "ref_R",
        "k_c_L", "k_d_L", "k_c_R", "k_d_R", "omega", "beta",
    )  # fmt: skip
    assert forage.names == app.names
    assert [s.dim for s in LAYERS.values()] == [5, 14, 14, 14, 7]
    thesis = [s for s in LAYERS.values() if s.name != "avoid"]  # avoid has no CPG: never drives a fallen robot
    assert all(len(s.units) == s.dim and s.units[-2:] == ("rad/s", "cmd/rad") for s in thesis)
    assert {s.name: s.section for s in LAYERS.values()} == {
        "balance": "§3.4.3.1", "approach": "§3.4.3.2", "mate": "§4.3 (Table 6)", "forage": "§4.2",
        "avoid": "ch. 4.4, ch. 7 (named, no law: ours)",
    }  # fmt: skip


def test_the_options_a_bundle_may_set_and_the_defaults():
    unit, speed = (str, ("rad", "deg")), (str, ("mean", "own"))
    assert {n: s.bundle_options for n, s in LAYERS.items()} == {
        "balance": {"angle_unit": unit},
        "approach": {
            "angle_unit": unit, "colour": (str, ("green", "red", "blue")), "d_target": (float, 0.0, 15.0),
            "wheel_speed": speed,
        },
        "mate": {
            "angle_unit": unit, "wheel_speed": speed, "d_thre": (float, 0.1, 15.0),
            "qr_timeout_s": (float, 0.1, 600.0), "retries": (int, 0, 100),
        },
        "forage": {
            "angle_unit": unit, "low_leds": (int, 0, 4), "steer": (str, ("c_x", "delta")),
            **{f"d_b{k}": (float, -1e4, 1e4) for k in range(4)}, "wheel_speed": speed,
        },
        "avoid": {"angle_unit": unit, "d_act_m": (float, 0.1, 0.8), "activation": (str, ("near", "near_moving"))},
    }  # fmt: skip
    assert spec("forage").defaults == {
        "angle_unit": "rad", "colour": "green", "d_target": 0.0, "low_leds": 1, "steer": "c_x",
        "d_b0": 21.0472, "d_b1": -31.7591, "d_b2": -74.8818, "d_b3": 2.0302, "wheel_speed": "mean",
    }  # fmt: skip
    assert spec("mate").defaults == {
        "angle_unit": "rad", "wheel_speed": "mean", "colour": "red", "d_target": 3.0, "d_thre": 3.0, "qr_timeout_s": 8.0,
        "backoff_s": 1.0, "retries": 3, "blue_s": 2.0,
    }  # fmt: skip
    assert spec("approach").resolve({"colour": "blue"}) == {
        "angle_unit": "rad", "colour": "blue", "d_target": 5.0, "wheel_speed": "mean",
    }  # fmt: skip
    with pytest.raises(TypeError, match="the forage layer has no option 'speed' .options: angle_unit, colour"):
        spec("forage").resolve({"speed": 1})


def test_lookups_name_what_is_wrong():
    from behaviours.layers import law

    with pytest.raises(KeyError, match="'fly' is not a layer .layers: balance, approach, mate, forage, avoid"):
        spec("fly")
    with pytest.raises(KeyError, match="'fly' is not a layer"):
        law("fly")


def test_a_new_layer_is_its_file_and_its_name_in_the_order(monkeypatch):
    """The recipe of docs/architecture.md: a layer file (here a module put in place of
    behaviours/layers/wander.py) with its SPEC and its Law, named in the order, gets a
    numpy class and a phone twin, which command the same; nothing else names it. A file
    whose SPEC has another name is refused, naming the file."""
    import types

    from behaviours import contract as c
    from behaviours.layers import ORDER, load
    from behaviours.stack import Command, hosted
    from hw.runtime import twins

    wander = types.ModuleType("behaviours.layers.wander")
    wander.SPEC = c.LayerSpec("wander", "ours", c.make_params(("speed",), ("cmd",), (100.0,), (10.0,)), (c.ANGLE_UNIT,))

    class Law(c.Law):
        spec = wander.SPEC

        def law(self, obs, below, messages):
            u = self.o.command(-self.p["speed"] * (1.0 + self.o.field(obs, 0)))
            return c.Out(u, u, below.screen, self.o.field(obs, 0) > 0, below.payload)

    wander.Law = Law
    monkeypatch.setitem(sys.modules, "behaviours.layers.wander", wander)
    specs, laws = load(ORDER + ("wander",))
    assert list(specs) == [*ORDER, "wander"] and laws["wander"] is Law
    batch, phone = hosted(laws)["wander"]([120.0]), twins(laws)["wander"]([120.0], {}, 0.005)
    batch.reset(1)
    for theta in (-0.1, 0.2):
        obs = np.zeros((1, 21))
        obs[0, 0] = theta
        out = batch.act(obs, Command.idle(1))
        motors, screen, active, payload = phone.act(obs[0].tolist(), ((0.0, 0.0), 0, None), None)
        assert motors == tuple(out.motors[0]) == (120.0 * (1 + theta),) * 2 and active == bool(out.active[0]) == (theta > 0)
    wander.SPEC = c.LayerSpec("roam", "ours", wander.SPEC.params, (c.ANGLE_UNIT,))
    with pytest.raises(ImportError, match="behaviours/layers/wander.py: its SPEC must be named 'wander'"):
        load(ORDER + ("wander",))


def test_the_cpg_on_floats_and_on_arrays_is_one_law():
    """The pure-Python CPG (the phone's) and CPGOscillator (numpy, the layers') on random
    omega, beta, dt and tilt rates. They are bit-identical where numpy's sin and cos are
    the C library's (as here: both call libm, and contract.sinc evaluates sin(x)/x as
    numpy.sinc(x / pi) does); a numpy with SIMD approximations of sin and cos (a few ulp)
    agrees to 1e-12 relative."""
    rng = np.random.default_rng(5)
    n = 200
    omega, beta = rng.uniform(-40.0, 40.0, n), rng.uniform(-1e4, 1e4, n)
    omega[0] = 0.0  # the limit omega -> 0: x_c integrates beta theta_dot
    dt = 0.005
    batch = CPGOscillator(omega, beta, dt)
    batch.reset(n)
    ones = [CPG(float(w), float(b), dt) for w, b in zip(omega, beta)]
    w = omega * dt
    libm = all(np.sin(v) == math.sin(v) and np.cos(v) == math.cos(v) for v in np.concatenate([w, w / 2]))
    for _ in range(300):
        rate = rng.normal(0.0, 3.0, n)
        y = batch.step(rate)
        y1 = np.array([c.step(float(r)) for c, r in zip(ones, rate)])
        x1 = np.array([c.xc for c in ones])
        if libm:
            assert np.array_equal(y, y1) and np.array_equal(batch.xc, x1)
        else:
            assert np.allclose(y, y1, rtol=1e-12, atol=1e-12 * np.abs(y1).max())
    assert ones[0].a == beta[0] * dt and ones[0].b == 0.0
    assert np.abs(y1).max() > 1.0  # it oscillated


def test_the_hunger_rule_on_floats_and_on_arrays():
    """Hungry from low_leds lit LEDs or fewer until all four are lit, the same on the
    phone's floats and the layers' arrays."""
    readings = [1.0, 0.75, 0.5, 0.25, 0.5, 0.75, 1.0, 0.5, 0.0, 1.0]
    expected = {
        1: [False, False, False, True, True, True, False, False, True, False],
        2: [False, False, True, True, True, True, False, True, True, False],
        0: [False] * 8 + [True, False],
    }
    for low, want in expected.items():
        was, got = False, []
        for leds in readings:
            was = hungry(was, leds, low)
            got.append(was)
        assert got == want, low
    batch = np.zeros(3, dtype=bool)
    rows = []
    for leds in readings:
        batch = hungry(batch, np.full(3, leds, dtype=np.float32), np.array([1, 2, 0]))
        rows.append(batch.copy())
    assert np.array(rows).T.tolist() == [expected[1], expected[2], expected[0]]
