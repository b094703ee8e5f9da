"""`caterpillar launch`: run the node graph: the plant and one node per segment."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from segment_controller.errors import CaterpillarError
from segment_controller.runtime import EXIT_INTERRUPTED

from ..run import options
from .common import print_summary

HELP = "run the node graph: the plant and one node per segment"
# the options a host gives for its own share of a run described by a run file
HOST_OPTIONS = ("foxglove", "secure", "tls_name")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The arguments of `caterpillar launch`: every run option (run/options.py) and where this host's
    share of the run is described and logged."""
    options.add_arguments(p)
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--log-dir", help="folder for the params file and the nodes' logs (default: a temp folder)")
    p.add_argument("--run-file", metavar="RUN.yaml",
                   help="the run description every host shares: written from the options if absent, read if present")
    p.add_argument("--part", action="append", default=[], metavar="PART",
                   help="this host's share of the run (repeatable): plant, segments=A-B, recorder=FILE.mcap, "
                   "monitor, discovery-server; default: every part")


def main(args: argparse.Namespace) -> int:
    """A thin user of caterpillar_bringup.api.Run."""
    import signal

    from ..api import Run
    from ..run import runfile
    from ..run.launch import sigterm_as_interrupt

    progress = sys.stderr.isatty() and not args.json
    run_file = Path(args.run_file) if args.run_file else None
    opts = options.from_arguments(args)
    if run_file is not None and run_file.exists():
        given = opts.given(but=HOST_OPTIONS)
        if given:
            raise runfile.RunFileError(f"{run_file} already describes the run: drop {', '.join(given)} "
                                       f"(or remove the file to describe a new run)")
        run = Run.from_run_file(run_file, args.part, log_dir=args.log_dir, progress=progress, foxglove=opts.foxglove,
                                secure=opts.secure, tls_name=opts.tls_name)
    else:
        run = Run(options=opts, parts=args.part, run_file=run_file, log_dir=args.log_dir, progress=progress)
    previous = signal.signal(signal.SIGTERM, sigterm_as_interrupt)  # a clean stop, as Ctrl-C
    interrupted = False
    try:
        with run:
            if run.domain >= 0:  # (on simulated hosts the domain is inside their namespaces)
                print(f"caterpillar launch: run {run.run_id} on domain {run.domain}; watch it from this host with "
                      f"`caterpillar topics` or `caterpillar echo /caterpillar/body/state` (from another host: "
                      f"add --domain {run.domain})", file=sys.stderr, flush=True)
            if run_file is not None and args.part and not args.json:
                print(f"caterpillar launch: run {run.run_id} on domain {run.domain} ({run_file}): start the other "
                      f"hosts' parts with --run-file {run_file} --part ...", file=sys.stderr)
            try:
                summary = run.wait()
            except KeyboardInterrupt:
                summary, interrupted = _stopped(run), True
    finally:
        signal.signal(signal.SIGTERM, previous)
    if "distance_cm" in summary:
        print_summary(summary, args.json)
    elif args.json:
        print(json.dumps(summary))
    else:
        print(f"run {summary['run_id']}: {', '.join(summary['parts'])} done ({summary['state']})")
    if interrupted:
        where = f" at tick {summary['final_tick']}" if "final_tick" in summary else ""
        print(f"caterpillar launch: interrupted{where}", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0


def _stopped(run) -> dict:
    """Ctrl-C (or SIGTERM) during a run: the run stops and gives the summary of its ticks so far,
    as `Run.stop()` does; a second Ctrl-C, or a run with no body state yet, ends it without one."""
    run.stop()
    try:
        return run.wait()
    except CaterpillarError:
        raise KeyboardInterrupt from None
