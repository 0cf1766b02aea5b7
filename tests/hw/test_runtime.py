import math
import subprocess
import sys

import numpy as np
import pytest

from arena.sensors.observer import Observer
from arena.tasks import FROZEN_BALANCE, HAND_GENES
from arena.world import ArenaConfig, World
from behaviours.bundle import bundle_dict, stack_from_bundle
from hw.runtime import Runtime, Safety

FORAGE = [7694, 924, 208, 7694, 924, 208, -300, -300, 600, 0, -600, 0, 27, 10000]
BUNDLE = bundle_dict([("balance", list(FROZEN_BALANCE), {}), ("forage", FORAGE, {"low_leds": 1})])


def test_the_phone_side_imports_no_numpy_casadi_or_opencv():
    modules = "hw.runtime, hw.phone, hw.ioio, hw.transport, hw.telemetry, hw.bridge"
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
    from behaviours.layers import Balance, Mate, Stack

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


def test_a_bundle_without_options_runs_the_same_layer_on_the_phone_and_in_the_simulator():
    """The option defaults have one home (bundle_format.OPTION_DEFAULTS): the approach
    layer's target colour once differed (green in the simulator, blue on the phone)."""
    from behaviours.bundle_format import OPTION_DEFAULTS, OBS_INDEX
    from behaviours.layers import Approach, Forage, Mate
    from hw import runtime

    for kind, layer in (("approach", Approach()), ("forage", Forage()), ("mate", Mate())):
        twin = runtime._KINDS[kind](kind, list(layer.spec.eta0), {}, 0.005) if kind != "mate" else \
            runtime._KINDS[kind](kind, list(layer.spec.eta0), {}, 0.005, role="sender")  # fmt: skip
        colour = OPTION_DEFAULTS[kind]["colour"]
        assert layer.colour == colour and twin.ic == OBS_INDEX[f"{colour}_{twin.cue}"]
        assert layer.d_target == twin.d_target == OPTION_DEFAULTS[kind]["d_target"]
