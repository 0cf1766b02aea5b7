"""Measure where a phone camera in the arena can read another robot's QR screen.

Two upright robots face each other; the sender shows a QR code of a genome-sized payload
(the 14 approach parameters, an id and a checksum, as the mating layer sends); the
receiver renders its full-resolution view of the screen (:func:`arena.sensors.qr.qr_view`)
and decodes it with ``cv2.QRCodeDetector``. The sender is placed at a distance (camera
to screen, along the receiver's axis) and turned by an angle about the vertical, and a
row of the table prints ``Y`` where decoding succeeded. The thesis reports QR codes
readable at 1-3 dm (§4.3).

Run: ``python benchmarks/qr_range.py`` (``--distances``, ``--angles`` to change the grid;
``--agreement N`` for the two readers' agreement).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or os.curdir) != _HERE]

import numpy as np  # noqa: E402

from arena.sensors.camera import Camera, CameraParams, camera_poses  # noqa: E402
from arena.sensors.qr import qr_geometry, read_qr  # noqa: E402
from arena.world import ArenaConfig, World  # noqa: E402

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
    cam: CameraParams | None = None,
    payload: str = GENOME_PAYLOAD,
    reader: str = "decode",
) -> bool:
    """Whether robot 0 reads robot 1's QR screen at this distance and angle."""
    cam = cam or CameraParams(qr_max_range_m=10.0)
    w = World(ArenaConfig(n_robots=2, n_chargers=0, start="upright", size_m=(4.0, 4.0)), np.random.default_rng(0))
    camera = Camera(w, cam)
    w.x[:] = 0.0
    w.x[0, 6:8] = (1.0, 2.0)
    w.payloads[1] = payload
    w.screens[1] = 3
    c0, _ = camera_poses(w.x[:1], camera.body, cam)
    a = math.radians(angle_deg)
    # place the sender so that its screen centre is distance_m ahead of the camera
    axle_to_screen = camera.body.screen_offset_m
    w.x[1, 4] = math.pi + a
    w.x[1, 6:8] = (c0[0, 0] + distance_m + axle_to_screen * math.cos(a), 2.0 + axle_to_screen * math.sin(a))
    w.sync()
    return read_qr(camera, 0, reader) is not None


def table(distances, angles, cam=None, reader: str = "decode") -> dict[float, list[bool]]:
    return {a: [decodes(d, a, cam, reader=reader) for d in distances] for a in angles}


#: payloads of the agreement sample: a genome, a robot id, 60 and 5 characters
SAMPLE_PAYLOADS = (GENOME_PAYLOAD, '{"id": "robot_1"}', "x" * 60, "hello")


def random_views(n: int, seed: int = 0, cam: CameraParams | None = None):
    """``n`` random two-robot worlds in which robot 1's QR screen lies wholly inside robot
    0's full-resolution view: tilts of both robots -0.4..0.6 rad, distances 0.12-0.55 m,
    lateral offsets up to 0.15 m, the sender turned up to 80°, a payload of
    :data:`SAMPLE_PAYLOADS`. Yields the world's :class:`Camera` (world and camera reused
    between yields)."""
    cam = cam or CameraParams(qr_max_range_m=10.0, qr_max_angle_deg=90.0)
    w = World(ArenaConfig(n_robots=2, n_chargers=0, start="upright", size_m=(4.0, 4.0)), np.random.default_rng(0))
    camera = Camera(w, cam)
    rng = np.random.default_rng(seed)
    made = 0
    while made < n:
        w.payloads[1] = SAMPLE_PAYLOADS[rng.integers(len(SAMPLE_PAYLOADS))]
        w.screens[1] = 3
        w.x[:] = 0.0
        w.x[0, 6:8] = (1.0, 2.0)
        w.x[0, 2], w.x[1, 2] = rng.uniform(-0.4, 0.6, 2)
        c0, _ = camera_poses(w.x[:1], camera.body, cam)
        d, off, yaw = rng.uniform(0.12, 0.55), rng.uniform(-0.15, 0.15), rng.uniform(-80, 80)
        w.x[1, 4] = math.pi + math.radians(yaw)
        w.x[1, 6:8] = (c0[0, 0] + d, 2.0 + off)
        w.x[0, 4] = rng.uniform(-0.2, 0.2)
        w.sync()
        if qr_geometry(camera, [(0, 1)])[0][0]:
            made += 1
            yield camera


def agreement(n: int, seed: int = 0) -> tuple[float, int, int]:
    """How often ``reader="geometry"`` agrees with decoding the rendered crop over
    :func:`random_views`: (fraction, views, decoded by OpenCV)."""
    cam = CameraParams(qr_max_range_m=10.0, qr_max_angle_deg=90.0)
    same = decoded = 0
    for camera in random_views(n, seed, cam):
        real = read_qr(camera, 0, "decode") is not None
        same += real == (read_qr(camera, 0, "geometry") is not None)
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
