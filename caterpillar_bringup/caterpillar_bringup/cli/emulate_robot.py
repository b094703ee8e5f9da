"""`caterpillar emulate-robot`: an emulated motor-driver board of the 4-segment robot on a pty."""

from __future__ import annotations

import argparse
import sys
import time

from segment_controller import signals

from ..science import config

HELP = "an emulated motor-driver board of the 4-segment robot on a pty"


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The arguments of `caterpillar emulate-robot`."""
    p.add_argument("--config", help="the body from a model config (robot_crawling, robot_inching, or a YAML file): "
                   "masses, springs, grip layout and length range; its segment count wins over --segments")
    p.add_argument("--segments", type=int, default=4, help="segments the board reports (default 4)")
    p.add_argument("--tape", action="store_true", help="low-friction tape on segments 1 and 2 (inching)")
    p.add_argument("--relax", action="store_true", help="relax the motors on command timeout instead of holding")
    p.add_argument("--noise", type=float, default=2.0, help="photoreflector noise (counts, std)")
    p.add_argument("--corrupt-every", type=int, default=0, metavar="N",
                   help="fault injection: corrupt one byte of every N-th frame the board sends")
    p.add_argument("--backdrive", type=float, help="how much the tendon's tension back-drives the motors "
                   "(0: rigid; default: plant_sim.emulator.RobotSpec)")
    p.add_argument("--link", metavar="PATH", help="also make PATH a symlink to the pty: a stable port name, "
                   "so a restarted emulator is found again (launch --reconnect)")
    p.add_argument("--seed", type=int, default=0)


def main(args: argparse.Namespace) -> int:
    """Run `caterpillar emulate-robot`: print the emulated board's port and serve it until Ctrl-C
    or SIGTERM; return 0."""
    from plant_sim.emulator import RobotEmulator, RobotSpec

    spec = {"n_segments": args.segments, "tape": args.tape, "seed": args.seed, "relax_on_timeout": args.relax,
            "noise": args.noise, "corrupt_every": args.corrupt_every}
    if args.backdrive is not None:
        spec["backdrive"] = args.backdrive
    if args.config:  # the body of a model config: masses, springs, grip layout, length range
        cfg = config.load(args.config)
        radius = RobotSpec.radius
        spec.update(n_segments=cfg.n_oscillators, L_bar=cfg.L_bar, p=cfg.p, body=cfg.chain_params(),
                    angle_max=2 * cfg.A * cfg.L_bar / radius)  # L from L_bar down to L_bar (1 - 2A)
    import signal

    emu = RobotEmulator(RobotSpec(**spec), link=args.link)
    signals.stop_on(emu._stop, (signal.SIGTERM,))  # like Ctrl-C: close the pty, remove the link
    emu.start()
    print(emu.port, flush=True)  # once the board runs: a caller may open the port at once
    via = f" (-> {emu.pty})" if args.link else ""
    grip = " ".join(f"{a:g}" for a in emu.body.alpha[0])
    print(f"emulated {emu.spec.n_segments}-segment board on {emu.port}{via} (grip per mass: {grip}); "
          "Ctrl-C stops", file=sys.stderr, flush=True)
    try:
        while emu.thread.is_alive():
            time.sleep(0.2)
    finally:
        emu.stop()
    return 0
