import math
import subprocess
import sys

import numpy as np
import pytest

from arena.sensors.observer import Observer
from arena.scenario import FROZEN_BALANCE, HAND_GENES
from arena.world import ArenaConfig, World
from behaviours.bundle import bundle_dict, stack_from_bundle
from behaviours.layers import spec as spec_of
from hw.runtime import Runtime, Safety

FORAGE = [7694, 924, 208, 7694, 924, 208, -300, -300, 600, 0, -600, 0, 27, 10000]
BUNDLE = bundle_dict([("balance", list(FROZEN_BALANCE), {}), ("forage", FORAGE, {"low_leds": 1})])


def test_the_phone_side_imports_no_numpy_casadi_or_opencv():
    modules = "behaviours.contract, hw.runtime, hw.phone, hw.ioio, hw.transport, hw.telemetry, hw.bridge"
    code = f"import sys, {modules}; print(sorted(m for m in ('numpy', 'casadi', 'cv2') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_runtime_commands_equal_the_simulator_stack_on_the_same_observations():
    """A forage episode in the arena, from lying: the pure-Python runtime, fed the same
    observations, commands what the batched stack commands (to 1e-9)."""
    w = World(
        ArenaConfig(n_robots=1, n_chargers=1, size_m=(3.0, 3.0), start="lying", battery_level=0.2),
        np.random.default_rng(3),
    )
    obs = Observer(w, vision="analytic", read_qr=False)
    stack = stack_from_bundle(BUNDLE)
    stack.reset(1)
    rt = Runtime(BUNDLE)
    worst, moving = 0.0, 0
    for _ in range(3000):
        o = obs.observe()
        sim = stack.act(o).motors[0]
        ours = rt.command([float(v) for v in o[0]])[0]
        worst = max(worst, abs(sim[0] - ours[0]), abs(sim[1] - ours[1]))
        moving += abs(sim[0] - sim[1]) > 1.0  # the forage layer steered
        w.step(np.array([sim]))
        obs.after_step()
    assert worst <= 1e-9 and moving > 100


def _obs(theta=0.0, **kw):
    from agents.observation import INDEX, OBSERVATION_NAMES

    o = [0.0] * len(OBSERVATION_NAMES)
    o[INDEX["theta"]] = theta
    o[INDEX["battery_leds"]] = 1.0
    for k, v in kw.items():
        o[INDEX[k]] = v
    return o


def test_safety_stops_the_motors():
    rt = Runtime(bundle_dict([("balance", list(FROZEN_BALANCE), {})]), safety=Safety(max_slew=200.0))
    tick = rt.step(_obs(0.05), stamp_s=0.0, now_s=0.001)
    assert tick.motors == (200.0, 200.0) and tick.stopped == ""  # slew-limited from 0
    assert rt.step(_obs(0.05), 0.005, 0.006).motors == pytest.approx((7694 * 0.05, 7694 * 0.05))  # within the slew
    assert rt.step(_obs(0.05), stamp_s=0.0, now_s=0.03).stopped == "stale sensors"
    assert rt.last == (0.0, 0.0)  # off at once, not slew-limited
    assert rt.step(_obs(0.05), stamp_s=0.09, now_s=0.09).stopped == "stalled loop"  # 60 ms since the last tick
    assert rt.step(_obs(math.radians(85)), 0.095, 0.095).stopped == "fallen"
    ap = Runtime(bundle_dict([("balance", list(FROZEN_BALANCE), {}), ("approach", FORAGE, {"colour": "blue"})]))
    assert ap.step(_obs(0.0, blue_visible=1.0, blue_D=0.8), 0.0, 0.0).stopped == "forced stop at D <= 1"
    assert ap.step(_obs(0.0, blue_visible=1.0, blue_D=4.0), 0.005, 0.005).stopped == ""


def test_the_mate_layer_equals_the_simulator_handshake():
    """A sender and a receiver, each fed a scripted observation sequence (the heart
    coming near, blue appearing; a corrupted then a valid QR text): the runtime's
    motors, screens and payloads equal the simulator stack's at every tick, and both
    complete the handshake."""
    from agents.observation import INDEX
    from behaviours.genome import Genome, encode
    from behaviours.stack import LAYER_CLASSES, Stack

    Balance, Mate = LAYER_CLASSES["balance"], LAYER_CLASSES["mate"]
    mate_genes = list(HAND_GENES)
    bundle = bundle_dict([("balance", list(FROZEN_BALANCE), {}), ("mate", mate_genes, {"qr_timeout_s": 0.5})])
    good = encode(Genome("robot_9", "mate", tuple(mate_genes)))
    for role, code in (("sender", 1), ("receiver", 0)):
        sim_layer = Mate(
            mate_genes, roles=[code], payload=encode(Genome("robot_0", "mate", tuple(mate_genes))), qr_timeout_s=0.5
        )
        stack = Stack([Balance(FROZEN_BALANCE), sim_layer])
        stack.reset(1)
        rt = Runtime(bundle, role=role, robot_id="robot_0")
        screens = set()
        for k in range(1000):
            o = _obs(0.01 * math.sin(k / 30), theta_dot=0.2 * math.cos(k / 30), phi_dot_L=0.5, phi_dot_R=0.4)
            d = max(1.5, 8.0 - k * 0.02)  # the heart comes near
            o[INDEX["red_visible"]], o[INDEX["red_D"]], o[INDEX["red_c_x"]] = 1.0, d, 0.05
            o[INDEX["blue_visible"]] = 1.0 if k >= 700 else 0.0  # blue late, after two timeouts
            msg = good[:-3] + "}}}" if k == 100 else (good if k == 200 else None)
            sim = stack.act(np.array([o]), [msg])
            motors, screen, payload = rt.command(o, msg)
            assert motors == pytest.approx(tuple(sim.motors[0]), abs=1e-9), (role, k)
            assert screen == int(sim.screen[0]) and payload == sim.payloads[0], (role, k)
            screens.add(screen)
        layer = rt.layers[1]
        assert layer.completed and bool(sim_layer.completed[0])
        if role == "receiver":
            assert layer.rejected == 1 and layer.received.id == "robot_9" and screens == {1, 2, 0}
        else:
            assert layer.tries == 2 and 3 in screens  # timed out twice, then completed on blue


def test_the_runtime_refuses_bad_roles():
    with pytest.raises(ValueError, match="'sender' or 'receiver'"):
        Runtime(bundle_dict([("balance", list(FROZEN_BALANCE), {}), ("mate", list(HAND_GENES), {})]), role="boss")


def test_the_phone_loop_passes_decoded_qr_texts_to_the_mate_layer():
    from behaviours.genome import Genome, encode
    from hw.phone import ImuSample, PhoneLoop

    class Link:  # a board that sends nothing and takes everything
        closed, sent = False, b""

        def send(self, data):
            self.sent += data

        def receive(self, timeout_s=0.0):
            return b""

        def close(self):
            self.closed = True

    class Imu:
        def latest(self, now_s):
            return ImuSample(0.0, 0.0, now_s)

    texts = {3: "not a genome", 5: encode(Genome("robot_7", "mate", tuple(HAND_GENES)))}
    bundle = bundle_dict([("balance", list(FROZEN_BALANCE), {}), ("mate", list(HAND_GENES), {})])
    phone = PhoneLoop(Runtime(bundle, role="receiver"), Link(), Imu(), qr=lambda t: texts.get(round(t / 0.005)))
    phone.running = True  # no handshake with this board
    screens = [phone.tick(k * 0.005).screen for k in range(8)]
    assert screens == [1, 1, 1, 1, 1, 2, 2, 2]  # heart; the bad text is refused; blue after the genome
    mate = phone.runtime.layers[1]
    assert mate.rejected == 1 and mate.received.id == "robot_7"


@pytest.mark.parametrize("dt_s", [0.0, -0.005, float("nan"), float("inf"), True, 10**400])
def test_the_runtime_refuses_a_bad_control_period(dt_s):
    with pytest.raises(ValueError, match=r"dt_s must be a control period in \(0, 1\] s"):
        Runtime(bundle_dict([("balance", list(FROZEN_BALANCE), {})]), dt_s=dt_s)


def test_the_runtime_refuses_an_unhashed_or_changed_bundle():
    from behaviours.bundle_format import BundleError

    data = bundle_dict([("balance", list(FROZEN_BALANCE), {})])
    unhashed = {k: v for k, v in data.items() if k != "hash"}
    with pytest.raises(BundleError, match=r"^\$\.hash: missing"):
        Runtime(unhashed)
    flipped = {**data, "layers": [{**data["layers"][0], "params": [-v for v in data["layers"][0]["params"]]}]}
    with pytest.raises(BundleError, match="^hash does not match"):
        Runtime(flipped)


def test_a_difference_between_the_two_hosts_fails_the_equivalence_test_naming_the_layer(monkeypatch):
    """The laws are written once; what can differ is the operations the two hosts give
    them. A planted difference (the phone's maximum taking the minimum) is caught."""
    from behaviours.contract import Floats

    monkeypatch.setattr(Floats, "maximum", staticmethod(lambda a, b: a if a <= b else b))
    with pytest.raises(AssertionError, match="avoid"):
        _compare("avoid")


def _random_obs(rng, seen_p) -> np.ndarray:
    """An observation with the tilt on both sides of the 20 deg threshold, every battery
    reading, charging or not, and each colour seen (at any D, with the probability in
    ``seen_p``) or not (the substitutes)."""
    from agents.observation import INDEX, INVISIBLE_CX, INVISIBLE_D, OBSERVATION_NAMES, TARGET_COLOURS

    o = np.zeros(len(OBSERVATION_NAMES))
    o[INDEX["theta"]] = rng.uniform(-0.6, 0.6)
    o[INDEX["theta_dot"]] = rng.normal(0.0, 3.0)
    o[INDEX["phi_dot_L"]], o[INDEX["phi_dot_R"]] = rng.normal(0.0, 10.0, 2)
    o[INDEX["battery_leds"]] = rng.integers(0, 5) / 4
    o[INDEX["charging"]] = rng.random() < 0.2
    for c, p in zip(TARGET_COLOURS, seen_p):
        seen = rng.random() < p
        o[INDEX[f"{c}_visible"]] = seen
        o[INDEX[f"{c}_c_x"]], o[INDEX[f"{c}_c_y"]], o[INDEX[f"{c}_delta"]] = (
            rng.uniform(-0.3, 0.3, 3) if seen else (INVISIBLE_CX * rng.choice([-1, 1]), 0.0, INVISIBLE_CX)
        )
        o[INDEX[f"{c}_D"]] = rng.uniform(0.0, 10.0) if seen else INVISIBLE_D
    return o


def _random_options(spec, rng) -> dict:
    """Every option a bundle may set, drawn within its bounds: a positive float range
    log-uniformly and an integer half of the time from its 4 lowest values, so that short
    timeouts and few retries come up."""
    out = {}
    for name, check in spec.bundle_options.items():
        if check[0] is str:
            out[name] = str(rng.choice(check[1]))
        elif check[0] is int:
            hi = check[2] if rng.random() < 0.5 else min(check[2], check[1] + 3)
            out[name] = int(rng.integers(check[1], hi + 1))
        elif check[1] > 0:
            out[name] = float(np.exp(rng.uniform(np.log(check[1]), np.log(check[2]))))
        else:
            out[name] = float(rng.uniform(check[1], check[2]))
    return out


@pytest.mark.parametrize("name", list(__import__("behaviours.layers").layers.LAYERS))
def test_every_layer_of_the_registry_commands_what_its_scalar_twin_commands(name):
    """For every layer of behaviours.layers.LAYERS: the numpy layer and the phone's
    scalar twin, built from the same parameters (the spec's eta0 plus its reference
    scales times normal noise) and options (the defaults, then drawn within the bundle's
    bounds), given the same random observations and commands from below, are active at
    the same periods and then return the same motors, screen and payload (an inactive
    layer's command is not used). 40 episodes of up to 600 periods (one ends after 100
    inactive ones: a finished handshake) and more until 3000 active periods were compared.
    The motors agree to 1e-9: they are bit-identical where numpy's sin and cos are the
    C library's (here); a numpy with SIMD approximations of a few ulp carries those
    through the CPG."""
    _compare(name)


def _compare(name: str) -> None:
    """The comparison of the test above, for the layer ``name``."""
    from behaviours.layers import spec
    from behaviours.stack import LAYER_CLASSES, Command
    from hw.runtime import TWINS

    numpy_class, twin_class = LAYER_CLASSES[name], TWINS[name]
    s = spec(name)
    rng = np.random.default_rng(sum(map(ord, name)))
    compared = unsaturated = fallen = episodes = 0
    screens = set()
    while compared < 3000 or episodes < 40:
        params = list(np.asarray(s.eta0) + np.asarray(s.scales) * rng.normal(size=s.dim))
        options = {} if episodes == 0 else _random_options(s, rng)
        layer, twin = numpy_class(params, **options), twin_class(params, options, 0.005)
        assert layer.options == twin.options == s.resolve(options)
        layer.reset(1)
        seen_p = rng.choice([0.0, 0.02, 0.3, 0.9], 3)
        idle = 0
        for k in range(600):
            o = _random_obs(rng, seen_p)
            below = (tuple(rng.uniform(-1000.0, 1000.0, 2)), int(rng.integers(4)), None)
            nothing = np.array([None], dtype=object)
            out = layer.act(o[None, :], Command(np.array([below[0]]), np.array([below[1]]), np.zeros(1, bool), nothing))
            motors, screen, active, payload = twin.act(o.tolist(), below, None)
            assert active == bool(out.active[0]), (name, episodes, k)
            idle = 0 if active else idle + 1
            if idle >= 100:
                break
            if not active:  # the stack passes the command from below: what the layer says is unused
                continue
            assert motors == pytest.approx(tuple(out.motors[0]), rel=0, abs=1e-9), (name, episodes, k)
            assert screen == int(out.screen[0]) and payload == out.payloads[0], (name, episodes, k)
            compared += 1
            unsaturated += max(abs(m) for m in motors) < 999.0
            fallen += abs(o[0]) >= math.radians(20.0)
            screens.add(screen)
        episodes += 1
        assert episodes < 500, f"{name}: active in only {compared} periods of {episodes} episodes"
    assert unsaturated > 300 and fallen > 300  # the laws were compared, not only the clip
    assert len(screens) >= 2  # the screens from below passed, or the layer's own (mate: heart, QR)


@pytest.mark.parametrize("field", ["theta", "theta_dot", "range_front_m"])
def test_a_non_finite_sensor_stops_the_motors_and_stays_out_of_the_layers(field):
    """A NaN reading (a sensor fault; a ranger's voltage off its curve) stops the motors at
    once and never reaches the layers: the CPG stays finite and the next finite ticks
    command again (the slew ramp from 0)."""
    from agents.observation import INDEX

    bundle = bundle_dict([("balance", list(FROZEN_BALANCE), {}), ("avoid", list(spec_of("avoid").eta0), {})])
    rt = Runtime(bundle)
    t = 0.0
    for k in range(12):
        o = _obs(0.3, theta_dot=1.0, range_left_m=0.8, range_front_m=0.8, range_right_m=0.8)  # fallen: the CPG drives
        if 3 <= k < 9:
            o[INDEX[field]] = math.nan
        tick = rt.step(o, t, t)
        t += 0.005
        if 3 <= k < 9:
            assert tick.motors == (0.0, 0.0) and tick.stopped == f"non-finite sensor {field}", k
    assert all(math.isfinite(v) for v in (rt.layers[0].cpg.xc, rt.layers[0].cpg.yc))
    assert tick.stopped == "" and tick.motors != (0.0, 0.0)
