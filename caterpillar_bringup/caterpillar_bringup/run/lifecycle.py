"""The launcher as the plant's lifecycle manager: it configures the managed plant node as soon
as the plant's lifecycle services are up, and activates it once every node of the run is on the
graph; a configure that fails is followed by shutdown, so that the plant ends with its status.

Through the standard lifecycle_msgs services (`<plant>/change_state`, by transition label), as
`ros2 lifecycle set` does; the calls go out from the launcher's monitor node and are answered in
its thread, so `step` never waits.
"""

from __future__ import annotations

import time

from .errors import DiscoveryFailed, NodeFailed

GRAPH_LOOK_S = 0.25  # s between two looks at the graph's node list while waiting for the run's nodes


class PlantLifecycle:
    """Drives the plant `plant` (its fully qualified name) from unconfigured to active through
    `monitor`'s node; `expect` are the nodes the run needs on the graph before the plant may drive
    the body, `timeout` how long they (and the plant's services) may take from `t0`."""

    def __init__(self, monitor, plant: str, expect: list[str], timeout: float, t0: float) -> None:
        from lifecycle_msgs.srv import ChangeState

        self.monitor, self.plant, self.expect, self.timeout, self.t0 = monitor, plant, list(expect), timeout, t0
        self.client = monitor.node.create_client(ChangeState, f"{plant}/change_state")
        self.state = "unconfigured"  # unconfigured -> configuring -> inactive -> activating -> active | failed
        self.future = None
        self.unseen = list(expect)
        self._next_look = 0.0

    def _request(self, label: str):
        from lifecycle_msgs.srv import ChangeState

        request = ChangeState.Request()
        request.transition.label = label
        return self.client.call_async(request)

    def step(self, now: float | None = None) -> str:
        """One look, never waiting: send the next transition when its time has come; the state it
        is in. DiscoveryFailed when the plant's services or the run's nodes are not there within
        the timeout, NodeFailed when the plant refuses to activate."""
        now = time.monotonic() if now is None else now
        late = now - self.t0 > self.timeout
        if self.state == "unconfigured":
            if self.client.service_is_ready():
                self.future, self.state = self._request("configure"), "configuring"
            elif late:
                raise DiscoveryFailed(f"{self.plant}: its lifecycle services never appeared within "
                                      f"{self.timeout:g} s", node=self.plant)
        elif self.state == "configuring" and self.future.done():
            if self.future.result().success:
                self.state = "inactive"
            else:  # it said why on its stderr; shut down, it exits with that status
                self.future, self.state = self._request("shutdown"), "failed"
        elif self.state == "inactive":
            if now >= self._next_look:
                self._next_look = now + GRAPH_LOOK_S
                seen = {f"{ns.rstrip('/')}/{n}" for n, ns in self.monitor.node.get_node_names_and_namespaces()}
                self.unseen = [n for n in self.expect if n not in seen]
                if not self.unseen:
                    self.future, self.state = self._request("activate"), "activating"
                elif late:
                    s = "s" if len(self.unseen) > 1 else ""
                    raise DiscoveryFailed(f"{self.plant}: graph incomplete after {self.timeout:g} s: never saw "
                                          f"node{s} {', '.join(self.unseen)}", node=self.plant)
        elif self.state == "activating" and self.future.done():
            if not self.future.result().success:
                raise NodeFailed(f"{self.plant} refused to activate (its log says why)", node=self.plant)
            self.state = "active"
        return self.state
