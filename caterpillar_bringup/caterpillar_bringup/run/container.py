"""Several of the run's nodes in one process: the plant and segment nodes, composed.

    python -m caterpillar_bringup.run.container [--plant] --index 0,1,2 --ros-args ...

This is ROS 2's manual composition: each node is still its own rclpy node with its
own name, parameters, topics and remaps (the node-prefixed remap rules of the
command line reach only their node), and they talk over DDS as before; in one
process Fast DDS hands a sample from a writer to a reader of the same participant
without a transport, where between processes each one costs a shared-memory push,
a listener thread's wake-up and the executor's. Nothing a segment hears changes.

Exit codes are those of the nodes: the plant's (a failure, a mixed input), else a
segment's (3: an input timed out, 6: mixed inputs), 2 for a bad parameter.
"""

from __future__ import annotations

import argparse
import sys
import time

from rclpy.executors import ExternalShutdownException

LAST_PHASE_GRACE = 2.0  # s the hosted segments get, once the plant is done, to answer its last shears


class _Done:
    """When the process is done: the plant's run is complete and, in lockstep, every hosted
    segment has answered the plant's last shears (its phase of the tick after the plant's
    last, as a segment in a process of its own does before the launcher stops it), or
    LAST_PHASE_GRACE seconds have passed. Without the wait a composed run would end
    without those last phases (a recording of it would hold one phase a segment fewer)."""

    def __init__(self, plant, segments) -> None:
        self.plant, self.segments, self.since = plant, segments, None

    def __call__(self) -> bool:
        plant = self.plant
        if plant is not None and plant.ended:  # shut down, or its error processing is done
            return True
        if plant is None or not plant.complete:
            return False
        if plant.mode != "lockstep":
            return True
        if self.since is None:
            self.since = time.monotonic()
        return all(s.tick > plant.tick for s in self.segments) or time.monotonic() - self.since > LAST_PHASE_GRACE


def main(args=None) -> None:
    """Host the plant and the segment nodes the command line names in this process until the run
    is done; exit with the nodes' code (see the module docstring)."""
    from rclpy.utilities import remove_ros_args

    from plant_sim import node as plant_node
    from segment_controller import node as segment_node, runtime
    from segment_controller.errors import ParameterError

    argv = sys.argv if args is None else args
    ap = argparse.ArgumentParser(prog="container", description=__doc__.splitlines()[0])
    ap.add_argument("--plant", action="store_true", help="host the plant node too")
    ap.add_argument("--index", default="", help="the segment indices to host, a comma list")
    ap.add_argument("--executor", choices=runtime.EXECUTORS, default=runtime.DEFAULT_EXECUTOR)
    opts = ap.parse_args(remove_ros_args(args=argv)[1:])
    indices = [int(i) for i in opts.index.split(",") if i]
    code = 0
    plant, segments = None, []
    try:
        with runtime.ros_context(argv):
            try:
                plant = plant_node.PlantNode() if opts.plant else None
                segments = [segment_node.SegmentNode(k) for k in indices]
            except ParameterError as exc:
                print(f"error: {exc}", file=sys.stderr)
                sys.exit(runtime.EXIT_USAGE)
            ex = runtime.make_executor(opts.executor)
            for node in ([plant] if plant else []) + segments:
                ex.add_node(node)
            try:
                runtime.spin(ex, done=_Done(plant, segments))
                if plant and plant.complete:
                    plant.finish()
            except plant_node.PlantFailure as exc:
                plant.fail(exc)  # error processing: the body at rest, why on /diagnostics
                # a hosted segment stuck at an earlier tick, missing an input, is the root of the plant's
                # timeout (as the launcher reports across processes)
                stuck = segment_node.earliest_stall([n for n in segments if n.tick < plant.tick]) if (
                    exc.code == plant_node.EXIT_TIMEOUT) else None
                if stuck is not None:
                    exc = stuck
                    code = runtime.EXIT_TIMEOUT
                else:
                    code = exc.code
                (plant if stuck is None else segments[0]).get_logger().error(str(exc))
                print(f"error: {exc}", file=sys.stderr, flush=True)
            except (runtime.InputTimeout, runtime.MixedInputs) as exc:
                exc = segment_node.root_of_stall(segments, exc)
                (segments or [plant])[0].get_logger().error(str(exc))
                print(f"error: {exc}", file=sys.stderr, flush=True)
                code = runtime.EXIT_TIMEOUT if isinstance(exc, runtime.InputTimeout) else runtime.EXIT_MIXED
            finally:
                bound = runtime.bound_shutdown()
                segment_node.flush(segments)
                for node in segments:
                    node.finish()
                if plant:
                    plant.end()  # the shutdown transition: the body at rest, the backend closed
                    code = code or plant.exit_status()
                    plant.report()
                runtime.end_nodes(segments + ([plant] if plant else []), code, bound)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    sys.exit(code)


if __name__ == "__main__":
    main()
