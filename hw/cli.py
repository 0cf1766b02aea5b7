"""The deploy commands of ``phonebots`` (registered by :mod:`scenarios.cli`)::

    phonebots hil BUNDLE [--seconds 60] [--seed 0] [--start lying|upright] [--fault KIND@T]
                         [--excite A] [--scene SCENE.json] [--telemetry LOG] [--realtime]
    phonebots identify LOG --bundle BUNDLE [--out NEW] [--method sampled|eq2.3] [--q ...] [--r R]
    phonebots deploy BUNDLE --to HOST[:PORT] [--telemetry LOG --seconds S]
    phonebots phone --bundle PATH [--listen HOST:PORT] [--hil] [--seconds S]

The bridge token comes from the environment variable named by ``--token-env``
(default ``PHONEBOTS_TOKEN``), never from the command line (it would show in ``ps``).
Errors print one line and exit with status 2; ``hil`` exits 1 when the robot did not
stand up and balance (``--start upright`` starts 5 deg off upright:
:data:`hw.hil.UPRIGHT_TILT_DEG`) or, with ``--scene``, touched a wall or a box. A scene
file is a JSON object of :class:`hw.hil.Scene`'s fields, e.g. a wall 0.5 m ahead of the
rangers: ``{"room_m": [-1.5, -1.5, 0.57, 1.5]}``; it is read when the option is parsed
(at most 1 MB, :func:`untrusted.loads`; a bad field is named).

Every numeric option is checked when it is parsed (a finite number in its range, else
one line naming the option, status 2, before anything runs):

==========================  =====================================================
``hil --seconds``           balancing time, 0 < S <= 3600 s (an hour)
``hil --seed``              an integer, 0 <= N <= 2**32 - 1
``hil --excite``            command step amplitude, 0 <= A <= 1000 (the command range)
``hil --fault KIND@T``      KIND one of :data:`hw.hil.FAULTS`, 0 <= T <= 3600 s
``hil --scene FILE``        finite coordinates within +-1000 m, at most 256 boxes
``identify --q``            4 comma-separated weights, each 0 <= q <= 1e6
``identify --r``            the command weight, 0 < R <= 1e6
``deploy --seconds``        telemetry recording time, 0 < S <= 3600 s
``deploy --to``             HOST[:PORT], 1 <= PORT <= 65535 (default the bridge's 8765)
``phone --seconds``         0 < S <= 604800 s (a week); without it, until stopped
``phone --listen``          HOST:PORT, 0 <= PORT <= 65535 (0: any free port)
==========================  =====================================================
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

__all__ = ["add_parsers", "run"]

COMMANDS = ("hil", "identify", "deploy", "phone")
HIL_MAX_SECONDS = 3600.0
MAX_SEED = 2**32 - 1
MAX_EXCITE = 1000.0  # hw.hil.MAX_EXCITE (not imported here: it would load numpy for every command)
MAX_WEIGHT = 1e6
DEPLOY_MAX_SECONDS = 3600.0
PHONE_MAX_SECONDS = 7 * 24 * 3600.0


def _real(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def _in(value: float, lo: float, hi: float, lo_open: bool, unit: str, text: str) -> float:
    if (value <= lo if lo_open else value < lo) or value > hi:
        span = f"{'(' if lo_open else '['}{lo:g}, {hi:g}]"
        raise argparse.ArgumentTypeError(f"must lie in {span}{unit}, got {text}")
    return value


def _number(lo: float, hi: float, lo_open: bool = False, unit: str = ""):
    """An argparse type: a finite float in ``[lo, hi]`` (``(lo, hi]`` if ``lo_open``)."""

    def parse(text: str) -> float:
        return _in(_real(text), lo, hi, lo_open, unit, text)

    parse.__name__ = "number"
    return parse


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text[:40]!r}") from None
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"must lie in [0, 2**32 - 1], got {text[:40]}")
    return value


def _fault(text: str) -> dict:
    """``KIND@SECONDS`` as ``{"kind", "t_s"}``."""
    from hw.hil import FAULTS  # only when a fault is given: hw.hil loads numpy and casadi

    kind, at, t = text.partition("@")
    if not at:
        raise argparse.ArgumentTypeError(f"write KIND@SECONDS, e.g. stall@10, got {text!r}")
    if kind not in FAULTS:
        raise argparse.ArgumentTypeError(f"the kind in {text!r} must be one of {', '.join(FAULTS)}")
    return {"kind": kind, "t_s": _in(_real(t), 0.0, HIL_MAX_SECONDS, False, " s", t)}


def _scene(text: str):
    """A scene file (JSON) as a :class:`hw.hil.Scene`."""
    from hw.hil import Scene  # only when a scene is given: hw.hil loads numpy and casadi
    from untrusted import loads

    try:
        with open(text, "rb") as fh:
            raw = fh.read(1_000_001)
        return Scene.from_data(loads(raw, f"scene {text}", max_bytes=1_000_000))
    except OSError as exc:
        raise argparse.ArgumentTypeError(f"cannot read {text!r}: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{text}: {exc}") from None


def _weights(text: str) -> tuple[float, ...]:
    parts = text.split(",")
    if len(parts) != 4:
        raise argparse.ArgumentTypeError(f"takes 4 comma-separated numbers, got {text!r}")
    return tuple(_in(_real(v), 0.0, MAX_WEIGHT, False, "", v) for v in parts)


def _address(min_port: int):
    """An argparse type: ``HOST[:PORT]`` as ``(host, port or None)``, the port an
    integer in ``[min_port, 65535]``."""

    def parse(text: str) -> tuple[str, int | None]:
        host, colon, port = text.rpartition(":")
        if not colon:
            return text or "127.0.0.1", None
        try:
            value = int(port)
        except ValueError:
            raise argparse.ArgumentTypeError(f"write HOST[:PORT], got {text!r}") from None
        if not min_port <= value <= 65535:
            raise argparse.ArgumentTypeError(f"the port must lie in [{min_port}, 65535], got {port}")
        return host or "127.0.0.1", value

    parse.__name__ = "address"
    return parse


def _one_line_errors(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Parse errors as one line (``phonebots hil: error: argument --seconds: ...``) and
    status 2, as every other error of these commands; ``--help`` has the usage."""

    def error(message: str):
        parser.exit(2, f"{parser.prog}: error: {message} (see {parser.prog} --help)\n")

    parser.error = error
    return parser


def add_parsers(sub) -> None:
    p = _one_line_errors(sub.add_parser("hil", help="stand a simulated robot up with a bundle over the IOIO protocol"))
    p.add_argument("bundle")
    p.add_argument(
        "--seconds",
        type=_number(0.0, HIL_MAX_SECONDS, lo_open=True, unit=" s"),
        default=60.0,
        help="balancing time to show after standing up (0 < S <= 3600)",
    )
    p.add_argument("--seed", type=_seed, default=0, help="0 <= N <= 2**32 - 1")
    p.add_argument(
        "--start", choices=("lying", "upright"), default="lying", help="upright: 5 deg off upright (hw.hil)"
    )
    p.add_argument(
        "--fault", type=_fault, action="append", default=[], metavar="KIND@T", help="stall|drop_link|corrupt|stale_imu"
    )
    p.add_argument(
        "--excite",
        type=_number(0.0, MAX_EXCITE),
        default=0.0,
        help="random command steps (+-A, 0 <= A <= 1000) for identification",
    )
    p.add_argument(
        "--scene", type=_scene, default=None, metavar="FILE", help="walls and boxes for the rangers (JSON, hw.hil.Scene)"
    )
    p.add_argument("--telemetry", default=None, metavar="LOG", help="write the phone's telemetry (NDJSON)")
    p.add_argument("--realtime", action="store_true", help="run on the wall clock with threads (timing)")

    p = _one_line_errors(
        sub.add_parser("identify", help="fit (A, B) from a telemetry log and re-tune the balance gains")
    )
    p.add_argument("log")
    p.add_argument("--bundle", required=True, help="the bundle whose balance layer is re-tuned")
    p.add_argument("--out", default=None, help="the new bundle (default: LOG's folder/bundle_retuned.json)")
    p.add_argument("--method", choices=("sampled", "eq2.3"), default="sampled")
    p.add_argument(
        "--q", type=_weights, default=None, help="dlqr Q diagonal on [theta, theta_dot, phi_dot_L, phi_dot_R]"
    )
    p.add_argument("--r", type=_number(0.0, MAX_WEIGHT, lo_open=True), default=None, help="dlqr R on the command")

    p = _one_line_errors(sub.add_parser("deploy", help="push a bundle to a phone (and record its telemetry)"))
    p.add_argument("bundle")
    p.add_argument("--to", type=_address(1), required=True, metavar="HOST[:PORT]")
    p.add_argument("--token-env", default="PHONEBOTS_TOKEN")
    p.add_argument("--telemetry", default=None, metavar="LOG")
    p.add_argument(
        "--seconds",
        type=_number(0.0, DEPLOY_MAX_SECONDS, lo_open=True, unit=" s"),
        default=10.0,
        help="how long to record telemetry (0 < S <= 3600)",
    )

    p = _one_line_errors(sub.add_parser("phone", help="the phone side: bundle receiver and control loop"))
    p.add_argument("--bundle", required=True, help="where the current bundle lives")
    p.add_argument(
        "--listen", type=_address(0), default=("127.0.0.1", None), metavar="HOST:PORT", help="default port: 8765"
    )
    p.add_argument("--token-env", default="PHONEBOTS_TOKEN")
    p.add_argument("--hil", action="store_true", help="drive the simulated board and IMU (no robot)")
    p.add_argument(
        "--seconds",
        type=_number(0.0, PHONE_MAX_SECONDS, lo_open=True, unit=" s"),
        default=None,
        help="stop after this long (0 < S <= 604800; default: until stopped)",
    )


def _token(name: str) -> str:
    token = os.environ.get(name)
    if not token:
        raise ValueError(f"set the bridge token in the environment variable {name}")
    return token


def _hil(args) -> int:
    from behaviours.bundle import read_bundle
    from hw.hil import run_hil, run_hil_realtime

    bundle = read_bundle(args.bundle)
    stream = open(args.telemetry, "w", encoding="utf-8") if args.telemetry else None
    try:
        if args.realtime:
            out = run_hil_realtime(
                bundle, seconds=args.seconds, seed=args.seed, start=args.start, telemetry_stream=stream,
                scene=args.scene,
            )
            print(json.dumps(out, indent=2))
            return 0 if not (out["phone_fault"] or out["diverged"]) else 1
        result = run_hil(
            bundle,
            seconds=args.seconds,
            seed=args.seed,
            start=args.start,
            faults=args.fault,
            excite=args.excite,
            telemetry_stream=stream,
            scene=args.scene,
        )
    finally:
        if stream:
            stream.close()
    print(json.dumps(result.summary(), indent=2))
    if args.fault:
        return 0 if all((f["motors_off_after_s"] or 1.0) <= 0.02 for f in result.faults) else 1
    return 0 if result.success else 1


def _identify(args) -> int:
    import numpy as np

    from behaviours.bundle import read_bundle, write_bundle
    from hw.identify import DEFAULT_Q, DEFAULT_R, identify_log, retune
    from hw.telemetry import read_log

    records = read_log(args.log)
    bundle = read_bundle(args.bundle)
    fit = identify_log(records, method=args.method)
    q = DEFAULT_Q if args.q is None else args.q
    r = DEFAULT_R if args.r is None else args.r
    new, K = retune(bundle, fit["A"], fit["B"], q, r, source={"identified_from": str(args.log), "method": args.method})
    out = Path(args.out) if args.out else Path(args.log).with_name("bundle_retuned.json")
    write_bundle(out, new)
    np.set_printoptions(precision=6, suppress=True, linewidth=120)
    print(f"{fit['transitions']} transitions, dt = {fit['dt_s'] * 1e3:.3f} ms, method {args.method}")
    print(f"A =\n{fit['A']}\nB =\n{fit['B']}\nK = {K[0]}")
    print(f"new bundle: {out}", file=sys.stderr)
    return 0


def _deploy(args) -> int:
    from behaviours.bundle import read_bundle
    from hw.bridge import DEFAULT_PORT, push_bundle, stream_telemetry

    read_bundle(args.bundle)  # refuse to send what the phone would refuse
    host, port = args.to
    port = DEFAULT_PORT if port is None else port
    token = _token(args.token_env)
    reply = push_bundle(host, port, token, Path(args.bundle).read_bytes())
    print(f"pushed {args.bundle} to {host}:{port} (hash {reply.get('hash', '')[:12]})", file=sys.stderr)
    if args.telemetry:
        with open(args.telemetry, "w", encoding="utf-8") as fh:
            n = stream_telemetry(host, port, token, fh, args.seconds)
        print(f"{n} telemetry records in {args.telemetry}", file=sys.stderr)
    return 0


def _phone(args) -> int:
    import threading

    from behaviours.bundle import read_bundle
    from hw.bridge import DEFAULT_PORT, BundleReceiver

    if not args.hil:
        raise ValueError(
            "on a phone, run hw.phone.PhoneLoop with your IOIO link and IMU (docs/deploy.md); on this machine use --hil"
        )
    from hw.hil import run_hil_realtime

    host, port = args.listen
    port = DEFAULT_PORT if port is None else port
    restart = threading.Event()
    rx = BundleReceiver(_token(args.token_env), args.bundle, host, port, on_bundle=lambda data: restart.set())
    rx.start()
    print(f"phone: listening on {host}:{rx.port}, bundle {args.bundle}", file=sys.stderr)
    try:
        import time

        end = time.monotonic() + (math.inf if args.seconds is None else args.seconds)
        while time.monotonic() < end:
            restart.clear()
            try:
                bundle = read_bundle(args.bundle)
            except ValueError as exc:
                print(f"phone: no runnable bundle yet ({exc}); waiting for a push", file=sys.stderr)
                restart.wait(timeout=min(1.0, max(0.0, end - time.monotonic())))
                continue
            out = run_hil_realtime(
                bundle, seconds=max(0.0, end - time.monotonic()), start="lying", telemetry_stream=rx, stop=restart
            )
            print(f"phone: loop ended after {out['seconds']:.1f} s {out['phone_fault']}", file=sys.stderr)
    finally:
        rx.close()
    return 0


def run(args) -> int:
    return {"hil": _hil, "identify": _identify, "deploy": _deploy, "phone": _phone}[args.command](args)
