"""`caterpillar reproduce`: reproduce the paper's figures 4, 5, 7 and 9 and its claims."""

from __future__ import annotations

import argparse

HELP = "reproduce the paper's figures 4, 5, 7 and 9 and its claims"


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The arguments of `caterpillar reproduce`."""
    p.add_argument("--out", required=True, help="output folder for PNGs, results.json and results.md")
    p.add_argument("--quick", action="store_true", help="short runs (well under a minute)")
    p.add_argument("--seeds", type=int, default=None, help="seeds per configuration (default 3, quick 1)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--study", choices=("paper", "body", "all"), default="paper",
                   help="paper: figures 4, 5, 7, 9 and the claims (default); body: the open question on the "
                        "body with weight (MuJoCo): speed against the motors' mass, slopes and steps; all: both")
    p.add_argument("--plant", choices=("chain", "mujoco"), default="chain",
                   help="the body the paper's study runs on: the chain of eq. 2.1-2.5 (default) or the body with "
                        "weight in MuJoCo, the robot as its own body (the body study always runs on MuJoCo)")


def main(args: argparse.Namespace) -> int:
    """Run `caterpillar reproduce`: the paper's experiments, their figures and the claims table, and/or
    the body-with-weight study (--study), into --out; return 0."""
    from ..science import body_study, reproduce

    if args.study in ("paper", "all"):
        reproduce.main(out=args.out, quick=args.quick, seeds=args.seeds, progress=not args.no_progress,
                       plant=args.plant)
    if args.study in ("body", "all"):
        body_study.main(out=args.out, quick=args.quick, seeds=args.seeds, progress=not args.no_progress)
    return 0
