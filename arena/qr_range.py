"""Measure where a phone camera in the arena can read another robot's QR screen.

Two upright robots face each other; the sender shows a QR code of a genome-sized payload
(the 14 approach parameters, an id and a checksum, as the mating layer sends); the
receiver renders its full-resolution view of the screen (:func:`arena.camera.qr_view`)
and decodes it with ``cv2.QRCodeDetector``. The sender is placed at a distance (camera
to screen, along the receiver's axis) and turned by an angle about the vertical, and a
row of the table prints ``Y`` where decoding succeeded. The thesis reports QR codes
readable at 1-3 dm (§4.3).

Run: ``python -m arena.qr_range`` (``--distances``, ``--angles`` to change the grid).
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from arena import camera as C
from arena.world import ArenaConfig, World

#: A mating payload of the thesis's size: 14 parameters, an id and a CRC.
GENOME_PAYLOAD = json.dumps(
    {
        "v": 1,
        "id": "robot_1",
        "theta": [290.0, 955.0, 4.0, 226.0, 1096.0, 9.0, 204.0, 189.0, 1092.0, 48.0, -2230.0, -33.0, -11.0, 25.0],
        "crc": 2876543210,
    }
)


def decodes(
    distance_m: float,
    angle_deg: float,
    cam: C.CameraParams | None = None,
    payload: str = GENOME_PAYLOAD,
    reader: str = "decode",
) -> bool:
    """Whether robot 0 reads robot 1's QR screen at this distance and angle."""
    cam = cam or C.CameraParams(qr_max_range_m=10.0)
    w = World(ArenaConfig(n_robots=2, n_chargers=0, start="upright", size_m=(4.0, 4.0)), np.random.default_rng(0))
    w.x[:] = 0.0
    w.x[0, 6:8] = (1.0, 2.0)
    w.payloads[1] = payload
    w.screens[1] = 3
    c0, _ = C.camera_poses(w.x[:1], w.config.robot.wheel_radius_m, cam)
    a = math.radians(angle_deg)
    # place the sender so that its screen centre is distance_m ahead of the camera
    axle_to_screen = C.PHONE_THICK_M / 2 + 5e-4
    w.x[1, 4] = math.pi + a
    w.x[1, 6:8] = (c0[0, 0] + distance_m + axle_to_screen * math.cos(a), 2.0 + axle_to_screen * math.sin(a))
    w.sync()
    return C.read_qr(w, 0, cam, reader) is not None


def table(distances, angles, cam=None, reader: str = "decode") -> dict[float, list[bool]]:
    return {a: [decodes(d, a, cam, reader=reader) for d in distances] for a in angles}


#: payloads of the agreement sample: a genome, a robot id, 60 and 5 characters
SAMPLE_PAYLOADS = (GENOME_PAYLOAD, '{"id": "robot_1"}', "x" * 60, "hello")


def random_views(n: int, seed: int = 0, cam: C.CameraParams | None = None):
    """``n`` random two-robot worlds in which robot 1's QR screen lies wholly inside robot
    0's full-resolution view: tilts of both robots -0.4..0.6 rad, distances 0.12-0.55 m,
    lateral offsets up to 0.15 m, the sender turned up to 80°, a payload of
    :data:`SAMPLE_PAYLOADS`. Yields the worlds (reused between yields)."""
    cam = cam or C.CameraParams(qr_max_range_m=10.0, qr_max_angle_deg=90.0)
    w = World(ArenaConfig(n_robots=2, n_chargers=0, start="upright", size_m=(4.0, 4.0)), np.random.default_rng(0))
    rng = np.random.default_rng(seed)
    r = w.config.robot.wheel_radius_m
    made = 0
    while made < n:
        w.payloads[1] = SAMPLE_PAYLOADS[rng.integers(len(SAMPLE_PAYLOADS))]
        w.screens[1] = 3
        w.x[:] = 0.0
        w.x[0, 6:8] = (1.0, 2.0)
        w.x[0, 2], w.x[1, 2] = rng.uniform(-0.4, 0.6, 2)
        c0, _ = C.camera_poses(w.x[:1], r, cam)
        d, off, yaw = rng.uniform(0.12, 0.55), rng.uniform(-0.15, 0.15), rng.uniform(-80, 80)
        w.x[1, 4] = math.pi + math.radians(yaw)
        w.x[1, 6:8] = (c0[0, 0] + d, 2.0 + off)
        w.x[0, 4] = rng.uniform(-0.2, 0.2)
        w.sync()
        if C.qr_geometry(w, cam, [(0, 1)])[0][0]:
            made += 1
            yield w


def agreement(n: int, seed: int = 0) -> tuple[float, int, int]:
    """How often ``reader="geometry"`` agrees with decoding the rendered crop over
    :func:`random_views`: (fraction, views, decoded by OpenCV)."""
    cam = C.CameraParams(qr_max_range_m=10.0, qr_max_angle_deg=90.0)
    same = decoded = 0
    for w in random_views(n, seed, cam):
        real = C.read_qr(w, 0, cam, "decode") is not None
        same += real == (C.read_qr(w, 0, cam, "geometry") is not None)
        decoded += real
    return same / n, n, decoded


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--distances", type=float, nargs="+", default=[0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.6, 0.8]
    )
    ap.add_argument("--angles", type=float, nargs="+", default=[0, 15, 30, 40, 50, 60, 75])
    ap.add_argument("--reader", choices=("decode", "geometry"), default="decode")
    ap.add_argument(
        "--agreement", type=int, metavar="N", help="instead: agreement of the two readers over N random views"
    )
    ap.add_argument("--seed", type=int, default=2)
    args = ap.parse_args()
    if args.agreement:
        frac, n, decoded = agreement(args.agreement, args.seed)
        print(f"geometry reader agrees with OpenCV on {frac:.1%} of {n} random views ({decoded} decoded by OpenCV)")
        return
    print(f"payload {len(GENOME_PAYLOAD)} characters; distance (m) from the receiver's camera to the sender's screen")
    print("angle  " + " ".join(f"{d:5.2f}" for d in args.distances))
    for a, row in table(args.distances, args.angles, reader=args.reader).items():
        print(f"{a:4.0f}°  " + " ".join(f"{'Y' if ok else '.':>5s}" for ok in row))


if __name__ == "__main__":
    main()
