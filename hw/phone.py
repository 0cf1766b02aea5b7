r"""The phone side of a robot: IOIO handshake, sensors, the runtime, motor commands.

:class:`PhoneLoop` is the program that runs on the Android phone (pure Python: no
numpy, casadi or OpenCV here). Each control tick, at ``now_s``:

1. read what the board sent (:class:`hw.ioio.Decoder`): encoder edges into
   :class:`hw.ioio.Quadrature` (left A/B on pins 36/37, right on 34/35), the battery
   LED inputs (pins 22-25) and the infrared rangers' analog samples (pins 31-33, the
   board's analog status: ``range_left_m``, ``range_front_m``, ``range_right_m`` of
   :func:`range_from_volts` of each pin's voltage; until a sample has come, r_max:
   nothing in range);
2. take the latest IMU sample (``imu.latest(now_s)`` → :class:`ImuSample` or ``None``:
   the phone's tilt in rad and gyro rate in rad/s with the sensor's timestamp) and the
   other senses (``senses(now_s)`` → observation entries by name: vision features from
   the camera pipeline, ``charging`` from Android's battery manager) and a QR text
   decoded since the last tick (``qr(now_s)`` → str or None). On a phone with OpenCV the
   camera thread fills both from each 30 ms frame with :func:`agents.perception.
   blob_features_all` and :func:`agents.perception.decode_qr`; the control path
   itself imports neither;
3. assemble the observation vector of :mod:`agents.observation` (wheel speeds are
   encoder speeds, relative to the body, as in the simulator), run
   :meth:`hw.runtime.Runtime.step` (the stack and its safety limits), and write both
   wheels' direction pins and PWM duty (:func:`hw.ioio.motor_command`);
4. append a telemetry record (:mod:`hw.telemetry`).

Faults and how each one turns the motors off:

* a **stalled loop** (the tick thread blocked): :meth:`PhoneLoop.watchdog`, run from a
  separate thread every millisecond, writes zero duty when no tick has run for
  ``watchdog_s`` (15 ms: three missed 5 ms ticks);
* **stale sensors**: the runtime stops the motors when the IMU sample is older than its
  ``stale_s``;
* a **corrupt packet** from the board (a byte the protocol does not allow): motors off,
  soft close, the loop ends (``PhoneLoop.fault``);
* a **lost link**: the loop ends; the board resets its pins when its connection drops.
"""

from __future__ import annotations

import math
import threading
import time

from agents.observation import (
    BATTERY_LEDS,
    INDEX,
    INVISIBLE_CX,
    INVISIBLE_D,
    OBSERVATION_NAMES,
    RANGE_MAX_M,
    RANGE_MIN_M,
    RANGE_NAMES,
    TARGET_COLOURS,
)
from behaviours.bundle_format import calibration
from hw import ioio
from hw.runtime import Runtime, percentiles
from hw.transport import LinkLost

__all__ = ["ImuSample", "PhoneConfig", "PhoneLoop", "invisible_observation", "range_from_volts", "volts_from_range"]


class ImuSample:
    """One IMU reading: ``theta`` (rad, + leaning forward), ``theta_dot`` (rad/s) and the
    sensor's timestamp ``stamp_s`` on the loop's clock."""

    __slots__ = ("theta", "theta_dot", "stamp_s")

    def __init__(self, theta: float, theta_dot: float, stamp_s: float) -> None:
        self.theta, self.theta_dot, self.stamp_s = theta, theta_dot, stamp_s


class PhoneConfig:
    """Calibration and wiring the phone needs (defaults: the thesis's robot, Table 1).

    ``encoder_signs``: +1 or -1 per wheel so that forward rolling counts up (a wiring
    fact, checked once by rolling the robot forward by hand); the IMU offsets are
    subtracted from each reading. ``extrapolate_imu``: carry the latest IMU sample
    (0-6 ms old) forward to the tick, ``theta + a theta_dot + a^2 theta_ddot / 2`` and
    ``theta_dot + a theta_ddot`` with ``a`` its age (at most ``extrapolate_max_s``) and
    ``theta_ddot`` the gyro's difference over the last two samples.
    :meth:`from_bundle` reads the calibration from a bundle."""

    def __init__(
        self,
        counts_per_rev: int = 1920,
        pwm_freq_hz: float = 1000.0,
        interface_id: bytes = b"IOIO0003",
        encoder_signs: tuple = (1, 1),
        watchdog_s: float = 0.015,
        tilt_offset_rad: float = 0.0,
        gyro_offset_rad_s: float = 0.0,
        extrapolate_imu: bool = False,
        extrapolate_max_s: float = 0.01,
    ) -> None:
        if any(s not in (1, -1) for s in encoder_signs) or len(encoder_signs) != 2:
            raise ValueError(f"encoder_signs must be two of +1/-1, got {encoder_signs!r}")
        if not (isinstance(watchdog_s, (int, float)) and 0 < watchdog_s < 1):
            raise ValueError(f"watchdog_s must be in (0, 1) s, got {watchdog_s!r}")
        self.counts_per_rev, self.pwm_freq_hz, self.interface_id = counts_per_rev, pwm_freq_hz, interface_id
        self.encoder_signs, self.watchdog_s = tuple(encoder_signs), watchdog_s
        self.tilt_offset_rad, self.gyro_offset_rad_s = tilt_offset_rad, gyro_offset_rad_s
        self.extrapolate_imu, self.extrapolate_max_s = extrapolate_imu, extrapolate_max_s
        self.period, self.scale = ioio.pwm_period_for(pwm_freq_hz)

    @classmethod
    def from_bundle(cls, bundle: dict, interface_id: bytes = b"IOIO0003") -> PhoneConfig:
        """The phone's settings from a (checked) bundle's calibration."""
        cal = calibration(bundle)
        m, imu = cal["motor"], cal["imu"]
        return cls(
            counts_per_rev=m["counts_per_rev"],
            pwm_freq_hz=m["pwm_freq_hz"],
            interface_id=interface_id,
            encoder_signs=(m["encoder_sign_L"], m["encoder_sign_R"]),
            watchdog_s=cal["thresholds"]["watchdog_s"],
            tilt_offset_rad=imu["tilt_offset_rad"],
            gyro_offset_rad_s=imu["gyro_offset_rad_s"],
        )


#: the infrared ranger's calibration curve (a Sharp GP2Y0A21-class part, its data
#: sheet's "output voltage vs inverse distance" line): V = a / (L + l0) + v0, L in cm
#: (:func:`range_from_volts` reads it, :func:`volts_from_range` is its inverse)
SHARP_A_V_CM, SHARP_L0_CM, SHARP_V0_V = 22.74, 0.42, 0.117


def range_from_volts(volts: float) -> float:
    """A ranger reading in metres from its output voltage (the IOIO analog pin's
    ``getVoltage()``), by the calibration curve above, clipped to [r_min, r_max] of
    :mod:`agents.observation` (below ``v0`` nothing is in range: r_max)."""
    if volts <= SHARP_V0_V:
        return RANGE_MAX_M
    metres = (SHARP_A_V_CM / (volts - SHARP_V0_V) - SHARP_L0_CM) / 100.0
    return min(max(metres, RANGE_MIN_M), RANGE_MAX_M)


def volts_from_range(metres: float) -> float:
    """The ranger's output voltage at a reading of ``metres`` in [r_min, r_max] (the
    curve above; the simulated board's output, :mod:`hw.hil`): the inverse of
    :func:`range_from_volts` there."""
    if not RANGE_MIN_M <= metres <= RANGE_MAX_M:
        raise ValueError(f"a range reading is within [{RANGE_MIN_M}, {RANGE_MAX_M}] m, got {metres!r}")
    return SHARP_A_V_CM / (100.0 * metres + SHARP_L0_CM) + SHARP_V0_V


def invisible_observation() -> list:
    """An observation with every target unseen (the thesis's substitutes, §6) and
    nothing in the range sensor's span (r_max)."""
    o = [0.0] * len(OBSERVATION_NAMES)
    for name in RANGE_NAMES:
        o[INDEX[name]] = RANGE_MAX_M
    for c in TARGET_COLOURS:
        o[INDEX[f"{c}_c_x"]] = INVISIBLE_CX
        o[INDEX[f"{c}_delta"]] = INVISIBLE_CX
        o[INDEX[f"{c}_D"]] = INVISIBLE_D
    return o


class PhoneLoop:
    """One robot's phone program over a board link (module docstring)."""

    def __init__(
        self, runtime: Runtime, link, imu, senses=None, config: PhoneConfig | None = None, telemetry=None, qr=None
    ):
        self.runtime, self.link, self.imu = runtime, link, imu
        self.senses, self.qr = senses, qr
        self.config = cfg = config or PhoneConfig.from_bundle(runtime.bundle)
        self.telemetry = telemetry
        self.decoder = ioio.Decoder()
        self.wheels = {side: ioio.Quadrature(cfg.counts_per_rev) for side in ("left", "right")}
        self._enc_pins = {}
        for side in ("left", "right"):
            p = ioio.PINS[side]
            self._enc_pins[p["enc_a"]] = (side, 0)
            self._enc_pins[p["enc_b"]] = (side, 1)
        self._levels = {side: [False, False] for side in ("left", "right")}
        self.leds = dict.fromkeys(ioio.PINS["battery_leds"], False)
        self._ranger_index = {pin: INDEX[name] for pin, name in zip(ioio.PINS["rangers"], RANGE_NAMES)}
        self.established = None
        self.fault = ""
        self.running = False
        self.last_tick_s = None
        self.watchdog_stops = 0
        self._watchdog_fired = False
        self._obs = invisible_observation()
        self._last_sample = None
        self._accel = 0.0
        self._send_lock = threading.Lock()  # the tick and the watchdog threads both send

    # ------------------------------------------------------------------ connection
    def connect(self, timeout_s: float = 5.0, between=None) -> None:
        """The IOIO handshake: wait for the board's establish-connection message, check
        the protocol interface, then set up the motor, encoder, LED and ranger pins.
        ``between()`` is called while waiting (the HIL harness pumps its board there)."""
        deadline, step = time.monotonic() + timeout_s, 0.0 if between else 0.01
        supported = None
        sent_check = False
        while supported is None:
            if between:
                between()
            for msg in self.decoder.feed(self.link.receive(step)):
                if msg[0] == "established":
                    self.established = msg[1:]
                elif msg[0] == "interface":
                    supported = msg[1]
                else:
                    self._handle(msg)
            if self.established and not sent_check:
                self.link.send(ioio.check_interface(self.config.interface_id))
                sent_check = True
            if time.monotonic() > deadline:
                raise LinkLost(f"no IOIO handshake within {timeout_s} s")
        if not supported:
            self.link.send(ioio.soft_close())
            raise LinkLost(f"the board does not support interface {self.config.interface_id!r}")
        setup = ioio.motor_setup(self.config.pwm_freq_hz)
        for pin in ioio.PINS["battery_leds"]:
            setup += ioio.set_pin_digital_in(pin, "down") + ioio.set_change_notify(pin, True)
        self.link.send(setup + ioio.ranger_setup())
        self.running = True

    def _handle(self, msg: tuple) -> None:
        kind = msg[0]
        if kind == "digital_in":
            pin, level = msg[1], msg[2]
            if pin in self._enc_pins:
                side, ch = self._enc_pins[pin]
                lv = self._levels[side]
                lv[ch] = level
                self.wheels[side].update(lv[0], lv[1])
            elif pin in self.leds:
                self.leds[pin] = level
        elif kind == "analog_in":
            for pin, volts in msg[1]:
                if pin in self._ranger_index:
                    self._obs[self._ranger_index[pin]] = range_from_volts(volts)
        elif kind == "soft_close":
            raise LinkLost("the board closed the connection")

    # ------------------------------------------------------------------ control
    def _fail(self, reason: str) -> None:
        self.fault = reason
        self.running = False
        try:
            with self._send_lock:
                self.link.send(self._motor_bytes(0.0, 0.0) + ioio.soft_close())
        except LinkLost:
            pass
        self.link.close()

    def _motor_bytes(self, left: float, right: float) -> bytes:
        period = self.config.period
        return ioio.motor_command("left", left, period) + ioio.motor_command("right", right, period)

    def tick(self, now_s: float, message: str | None = None):
        """One control tick (module docstring); ``message`` is a QR text decoded from
        the camera since the last tick. Returns the runtime's :class:`hw.runtime.Tick`,
        or ``None`` once the loop has ended."""
        if not self.running:
            return None
        try:
            for msg in self.decoder.feed(self.link.receive(0.0)):
                self._handle(msg)
        except ioio.ProtocolError as exc:
            self._fail(f"corrupt packet: {exc}")
            return None
        except LinkLost as exc:
            self.fault, self.running = f"link lost: {exc}", False
            return None
        o = self._obs
        sample = self.imu.latest(now_s)
        stamp = -math.inf
        if sample is not None:
            last = self._last_sample
            if sample is not last:
                if last is not None and sample.stamp_s > last.stamp_s:
                    self._accel = (sample.theta_dot - last.theta_dot) / (sample.stamp_s - last.stamp_s)
                self._last_sample = sample
            theta = sample.theta - self.config.tilt_offset_rad
            rate = sample.theta_dot - self.config.gyro_offset_rad_s
            stamp = sample.stamp_s
            if self.config.extrapolate_imu:
                age = max(0.0, min(now_s - stamp, self.config.extrapolate_max_s))
                theta += age * rate + 0.5 * age * age * self._accel
                rate += age * self._accel
            o[INDEX["theta"]], o[INDEX["theta_dot"]] = theta, rate
        sl, sr = self.config.encoder_signs
        o[INDEX["phi_dot_L"]] = sl * self.wheels["left"].sample(now_s)
        o[INDEX["phi_dot_R"]] = sr * self.wheels["right"].sample(now_s)
        o[INDEX["battery_leds"]] = sum(self.leds.values()) / BATTERY_LEDS
        if self.senses is not None:
            for name, value in self.senses(now_s).items():
                o[INDEX[name]] = float(value)
        if message is None and self.qr is not None:
            message = self.qr(now_s)
        tick = self.runtime.step(o, stamp, now_s, message)
        try:
            with self._send_lock:
                self.link.send(self._motor_bytes(*tick.motors))
        except LinkLost as exc:
            self.fault, self.running = f"link lost: {exc}", False
            return None
        self.last_tick_s = now_s
        self._watchdog_fired = False
        if self.telemetry is not None:
            self.telemetry.record(now_s, stamp, o, tick)
        return tick

    @property
    def observation(self) -> tuple:
        """The observation of the last tick (:mod:`agents.observation`'s order)."""
        return tuple(self._obs)

    def watchdog(self, now_s: float) -> bool:
        """Motors off when no tick has run for ``watchdog_s``; True when it fired now."""
        if not self.running or self._watchdog_fired or self.last_tick_s is None:
            return False
        if now_s - self.last_tick_s <= self.config.watchdog_s:
            return False
        self._watchdog_fired = True
        self.watchdog_stops += 1
        try:
            with self._send_lock:
                self.link.send(self._motor_bytes(0.0, 0.0))
        except LinkLost as exc:
            self.fault, self.running = f"link lost: {exc}", False
        return True

    def close(self) -> None:
        """Motors off and soft close (the normal end of a run)."""
        if self.running:
            self._fail("")

    def run(self, seconds: float, clock=time.monotonic, stop=None) -> dict:
        """The fixed-rate loop in real time: a tick every ``runtime.dt_s`` on
        ``clock`` (drift-free: tick k is due at ``t0 + k dt``), the watchdog in its own
        thread every millisecond, until ``seconds`` pass, ``stop`` (a
        ``threading.Event``) is set or the loop ends on a fault. Returns the tick
        timing: lateness and period percentiles (s) and the number of ticks."""
        dt = self.runtime.dt_s
        done = threading.Event()

        def watch():
            while not done.is_set():
                self.watchdog(clock())
                time.sleep(0.001)

        watcher = threading.Thread(target=watch, name="phonebots-watchdog", daemon=True)
        watcher.start()
        t0 = clock()
        late, starts, k = [], [], 0
        try:
            while self.running and clock() - t0 < seconds and not (stop is not None and stop.is_set()):
                due = t0 + k * dt
                wait = due - clock()
                if wait > 0:
                    time.sleep(wait)
                now = clock()
                late.append(now - due)
                starts.append(now)
                self.tick(now)
                k += 1
                if now - due > 10 * dt:  # far behind (the process was suspended): re-anchor
                    t0, k = now, 1
        finally:
            done.set()
            watcher.join(timeout=1.0)
        periods = [b - a for a, b in zip(starts, starts[1:])]
        return {"ticks": len(starts), "lateness_s": percentiles(late), "period_s": percentiles(periods)}
