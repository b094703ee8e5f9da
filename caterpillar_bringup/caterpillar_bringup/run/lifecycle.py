"""The launcher as the plant's lifecycle manager: it configures the managed plant node as soon as
the plant's lifecycle services are up, and activates it once every node of the run is on the graph.

Through the standard lifecycle_msgs service (`<plant>/change_state`, by transition label), as
`ros2 lifecycle set` does; the calls go out from the launcher's monitor node and are answered in
its thread, so `step` never waits. Every run's plant has the same name, and a request reaches
every plant of that name on the domain, so the manager goes by what its own plant says of itself
(its status on /diagnostics, with the run's id, as the monitor hears it), not by the answers: a
request is sent again (after 0.25 s, 0.5 s when unanswered) until its own plant is in the state asked for. Another run's
plant that takes the request is no worse off: configure reads its own parameters, and an active
plant still drives its body only once its own graph is complete. A configure that fails ends the
plant's process with its status (`exit_on_configure_failure`, set by the launcher), which the
launcher reports.
"""

from __future__ import annotations

import time

from .errors import DiscoveryFailed

GRAPH_LOOK_S = 0.25  # s between two looks at the graph's node list while waiting for the run's nodes
RESEND_S = 0.25  # s: a transition answered but not yet in the plant's own status is asked for again
UNANSWERED_S = 0.5  # s: an unanswered request is dropped and sent again (a configure takes about 0.4 s)
DRIVING = ("waiting", "running", "complete")  # the plant's own status once active


class PlantLifecycle:
    """Drives the plant `plant` (its fully qualified name) from unconfigured to active through
    `monitor`'s node, by `monitor.plant_state` (this run's plant's own status); `expect` are the
    nodes the run needs on the graph before the plant may drive the body, `timeout` how long they
    (and the plant's services) may take from `t0`."""

    def __init__(self, monitor, plant: str, expect: list[str], timeout: float, t0: float) -> None:
        from lifecycle_msgs.srv import ChangeState

        self.monitor, self.plant, self.expect, self.timeout = monitor, plant, list(expect), timeout
        self.client = monitor.node.create_client(ChangeState, f"{plant}/change_state")
        self.future = None
        self.restart(t0)

    def restart(self, t0: float) -> None:
        """Drive a new plant process (a respawned one) from unconfigured, from `t0` on: what the monitor
        heard of the plant before is forgotten, and a request still in flight (to the plant before) dropped."""
        if self.future is not None and not self.future.done():
            self.client.remove_pending_request(self.future)
        self.t0, self.state, self.future, self.unseen = t0, "unconfigured", None, list(self.expect)
        self._next_look = self._next_send = 0.0
        self.monitor.plant_state = ""

    def _ask(self, label: str, now: float) -> None:
        """Ask for transition `label`, unless the last request went out within RESEND_S or, still
        unanswered, within UNANSWERED_S; one unanswered by then is dropped (it may have gone to a
        server that is gone: a killed plant's, until the graph forgets it)."""
        from lifecycle_msgs.srv import ChangeState

        pending = self.future is not None and not self.future.done()
        if now < self._next_send + (UNANSWERED_S - RESEND_S if pending else 0.0) or not self.client.service_is_ready():
            return
        if pending:
            self.client.remove_pending_request(self.future)
        request = ChangeState.Request()
        request.transition.label = label
        self.future = self.client.call_async(request)
        self._next_send = now + RESEND_S

    def step(self, now: float | None = None) -> str:
        """One look, never waiting: ask for the next transition when its time has come; the state
        the plant is in. DiscoveryFailed when the plant is not configured, or the run's nodes are not
        all on the graph, within the timeout."""
        now = time.monotonic() if now is None else now
        late = now - self.t0 > self.timeout
        said = self.monitor.plant_state
        if self.state == "unconfigured":
            if said in ("inactive", *DRIVING):
                self.state, self._next_send = "inactive", 0.0
            elif late:
                raise DiscoveryFailed(f"{self.plant}: never configured within {self.timeout:g} s (its lifecycle "
                                      f"services {'did not answer' if self.client.service_is_ready() else 'never appeared'})",
                                      node=self.plant)
            else:
                self._ask("configure", now)
        if self.state == "inactive":
            if said in DRIVING:
                self.state = "active"
            elif now >= self._next_look:
                self._next_look = now + GRAPH_LOOK_S
                seen = {f"{ns.rstrip('/')}/{n}" for n, ns in self.monitor.node.get_node_names_and_namespaces()}
                self.unseen = [n for n in self.expect if n not in seen]
                if not self.unseen:
                    self._ask("activate", now)
                elif late:
                    s = "s" if len(self.unseen) > 1 else ""
                    raise DiscoveryFailed(f"{self.plant}: graph incomplete after {self.timeout:g} s: never saw "
                                          f"node{s} {', '.join(self.unseen)}", node=self.plant)
        return self.state
