"""The deploy commands of ``phonebots`` (registered by :mod:`scenarios.cli`)::

    phonebots hil BUNDLE [--seconds 60] [--seed 0] [--start lying|upright] [--fault KIND@T]
                         [--excite A] [--telemetry LOG] [--realtime]
    phonebots identify LOG --bundle BUNDLE [--out NEW] [--method sampled|eq2.3] [--q ...] [--r R]
    phonebots deploy BUNDLE --to HOST[:PORT] [--telemetry LOG --seconds S]
    phonebots phone --bundle PATH [--listen HOST:PORT] [--hil] [--seconds S]

The bridge token comes from the environment variable named by ``--token-env``
(default ``PHONEBOTS_TOKEN``), never from the command line (it would show in ``ps``).
Errors print one line and exit with status 2; ``hil`` exits 1 when the robot did not
stand up and balance.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

__all__ = ["add_parsers", "run"]

COMMANDS = ("hil", "identify", "deploy", "phone")


def add_parsers(sub) -> None:
    p = sub.add_parser("hil", help="stand a simulated robot up with a bundle over the IOIO protocol")
    p.add_argument("bundle")
    p.add_argument("--seconds", type=float, default=60.0, help="balancing time to show after standing up")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--start", choices=("lying", "upright"), default="lying")
    p.add_argument("--fault", action="append", default=[], metavar="KIND@T", help="stall|drop_link|corrupt|stale_imu")
    p.add_argument("--excite", type=float, default=0.0, help="random command steps (+-A) for identification")
    p.add_argument("--telemetry", default=None, metavar="LOG", help="write the phone's telemetry (NDJSON)")
    p.add_argument("--realtime", action="store_true", help="run on the wall clock with threads (timing)")

    p = sub.add_parser("identify", help="fit (A, B) from a telemetry log and re-tune the balance gains")
    p.add_argument("log")
    p.add_argument("--bundle", required=True, help="the bundle whose balance layer is re-tuned")
    p.add_argument("--out", default=None, help="the new bundle (default: LOG's folder/bundle_retuned.json)")
    p.add_argument("--method", choices=("sampled", "eq2.3"), default="sampled")
    p.add_argument("--q", default=None, help="dlqr Q diagonal on [theta, theta_dot, phi_dot_L, phi_dot_R]")
    p.add_argument("--r", type=float, default=None, help="dlqr R on the command")

    p = sub.add_parser("deploy", help="push a bundle to a phone (and record its telemetry)")
    p.add_argument("bundle")
    p.add_argument("--to", required=True, metavar="HOST[:PORT]")
    p.add_argument("--token-env", default="PHONEBOTS_TOKEN")
    p.add_argument("--telemetry", default=None, metavar="LOG")
    p.add_argument("--seconds", type=float, default=10.0, help="how long to record telemetry")

    p = sub.add_parser("phone", help="the phone side: bundle receiver and control loop")
    p.add_argument("--bundle", required=True, help="where the current bundle lives")
    p.add_argument("--listen", default="127.0.0.1:8765", metavar="HOST:PORT")
    p.add_argument("--token-env", default="PHONEBOTS_TOKEN")
    p.add_argument("--hil", action="store_true", help="drive the simulated board and IMU (no robot)")
    p.add_argument("--seconds", type=float, default=float("inf"), help="stop after this long")


def _hostport(text: str, default_port: int) -> tuple[str, int]:
    host, _, port = text.rpartition(":") if ":" in text else (text, "", "")
    try:
        return (host or "127.0.0.1"), int(port) if port else default_port
    except ValueError:
        raise ValueError(f"{text!r} is not HOST[:PORT]") from None


def _token(name: str) -> str:
    token = os.environ.get(name)
    if not token:
        raise ValueError(f"set the bridge token in the environment variable {name}")
    return token


def _faults(specs: list[str]) -> list[dict]:
    out = []
    for spec in specs:
        kind, _, at = spec.partition("@")
        try:
            out.append({"kind": kind, "t_s": float(at)})
        except ValueError:
            raise ValueError(f"--fault {spec!r}: write KIND@SECONDS, e.g. stall@10") from None
    return out


def _hil(args) -> int:
    from behaviours.bundle import read_bundle
    from hw.hil import run_hil, run_hil_realtime

    bundle = read_bundle(args.bundle)
    stream = open(args.telemetry, "w", encoding="utf-8") if args.telemetry else None
    try:
        if args.realtime:
            out = run_hil_realtime(
                bundle, seconds=args.seconds, seed=args.seed, start=args.start, telemetry_stream=stream
            )
            print(json.dumps(out, indent=2))
            return 0 if not (out["phone_fault"] or out["diverged"]) else 1
        result = run_hil(
            bundle,
            seconds=args.seconds,
            seed=args.seed,
            start=args.start,
            faults=_faults(args.fault),
            excite=args.excite,
            telemetry_stream=stream,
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
    q = DEFAULT_Q if args.q is None else tuple(float(v) for v in args.q.split(","))
    if len(q) != 4:
        raise ValueError("--q takes 4 comma-separated numbers")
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
    host, port = _hostport(args.to, DEFAULT_PORT)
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

    host, port = _hostport(args.listen, DEFAULT_PORT)
    restart = threading.Event()
    rx = BundleReceiver(_token(args.token_env), args.bundle, host, port, on_bundle=lambda data: restart.set())
    rx.start()
    print(f"phone: listening on {host}:{rx.port}, bundle {args.bundle}", file=sys.stderr)
    try:
        import time

        end = time.monotonic() + args.seconds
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
