"""`caterpillar check-board`: check that a motor-driver board keeps the protocol (moves the motors)."""

from __future__ import annotations

import argparse
import json
import sys

HELP = "check that a motor-driver board keeps the protocol (moves the motors)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The arguments of `caterpillar check-board`."""
    p.add_argument("port")
    p.add_argument("--segments", type=int, default=4)
    p.add_argument("--calibration", metavar="YAML", help="actuator range and offsets (default: the defaults)")
    p.add_argument("--round-trip-ms", type=float, default=50.0, metavar="MS",
                   help="the hello check's bound on the p99 round trip (default 50, the protocol's); more for a "
                        "link with a latency of its own (a radio link, or an emulator on a busy machine)")
    p.add_argument("--json", action="store_true")


def main(args: argparse.Namespace) -> int:
    """Run `caterpillar check-board`: run the protocol checks on the board and print each result;
    return 1 if any fails, else 0."""
    import dataclasses

    from plant_sim.board_check import check_board
    from plant_sim.serial_backend import Calibration

    cal = Calibration.load(args.calibration, args.segments) if args.calibration else None
    if not args.round_trip_ms > 0:
        print(f"caterpillar check-board: --round-trip-ms must be positive, not {args.round_trip_ms}", file=sys.stderr)
        return 2
    results = check_board(args.port, args.segments, cal, round_trip_ms=args.round_trip_ms)
    if args.json:
        print(json.dumps([dataclasses.asdict(c) for c in results]))
    else:
        for c in results:
            print(c.line())
    failed = [c.name for c in results if c.ok is False]
    if failed:
        print(f"caterpillar check-board: {args.port} fails {len(failed)} of {len(results)} checks: "
              f"{', '.join(failed)} (see plant_sim/PROTOCOL.md)", file=sys.stderr)
        return 1
    return 0
