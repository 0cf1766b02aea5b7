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
    distance_m: float, angle_deg: float, cam: C.CameraParams | None = None, payload: str = GENOME_PAYLOAD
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
    return C.read_qr(w, 0, cam) is not None


def table(distances, angles, cam=None) -> dict[float, list[bool]]:
    return {a: [decodes(d, a, cam) for d in distances] for a in angles}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--distances", type=float, nargs="+", default=[0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.6, 0.8]
    )
    ap.add_argument("--angles", type=float, nargs="+", default=[0, 15, 30, 40, 50, 60, 75])
    args = ap.parse_args()
    print(f"payload {len(GENOME_PAYLOAD)} characters; distance (m) from the receiver's camera to the sender's screen")
    print("angle  " + " ".join(f"{d:5.2f}" for d in args.distances))
    for a, row in table(args.distances, args.angles).items():
        print(f"{a:4.0f}°  " + " ".join(f"{'Y' if ok else '.':>5s}" for ok in row))


if __name__ == "__main__":
    main()
