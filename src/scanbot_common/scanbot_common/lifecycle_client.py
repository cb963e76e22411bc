"""Asking a managed node to change its lifecycle state over DDS — what ``ros2 lifecycle`` and
Nav2's lifecycle manager send (lifecycle_msgs ``~/change_state`` / ``~/get_state``). Used by
``scanbot lifecycle`` (the pip-installed ROS has no ``ros2`` command) and by the tests."""

from __future__ import annotations

#: the transitions by name (from a primary state; ``shutdown`` picks the one of the state)
TRANSITIONS = ("configure", "activate", "deactivate", "cleanup", "shutdown")


def _transition_id(name: str, state: str) -> int:
    from lifecycle_msgs.msg import Transition

    if name == "shutdown":
        return {"unconfigured": Transition.TRANSITION_UNCONFIGURED_SHUTDOWN,
                "inactive": Transition.TRANSITION_INACTIVE_SHUTDOWN,
                "active": Transition.TRANSITION_ACTIVE_SHUTDOWN}.get(
                    state, Transition.TRANSITION_INACTIVE_SHUTDOWN)  # fmt: skip
    ids = {"configure": Transition.TRANSITION_CONFIGURE,
           "activate": Transition.TRANSITION_ACTIVATE,
           "deactivate": Transition.TRANSITION_DEACTIVATE,
           "cleanup": Transition.TRANSITION_CLEANUP}  # fmt: skip
    if name not in ids:
        raise ValueError(f"transition: one of {', '.join(TRANSITIONS)}, got {name!r}")
    return ids[name]


#: how long a call waits for the service to be discovered, then for its answer. Discovery of
#: a new client under load (colcon testing packages in parallel on 2 cores) was measured to
#: take more than 10 s once in CI, so the default is generous; a call on a node that already
#: asked the same service reuses its client and does not wait for discovery again.
DEFAULT_TIMEOUT_S = 30.0
#: a request unanswered this long is sent again (until the timeout): Fast DDS can report the
#: service ready once the client's request writer has matched, before the server's reply
#: writer has matched the client's reader — that first reply is lost (seen in a clean-clone
#: `make test` under load: "/navigator/get_state: no answer within 30 s", the service ready).
RESEND_S = 2.0
#: how long a transition request waits for its answer before the state is asked (a transition
#: can take seconds on a busy machine: sent again too soon it would be applied twice)
TRANSITION_WAIT_S = 10.0
PRIMARY_STATES = ("unconfigured", "inactive", "active", "finalized")
#: the primary state each transition ends in
TARGET_STATE = {"configure": "inactive", "activate": "active", "deactivate": "inactive",
                "cleanup": "unconfigured", "shutdown": "finalized"}  # fmt: skip


def _client(node, srv_type, service: str):
    """The node's client for ``service``, created once and kept on the node (destroyed with
    it): creating one per call made every call wait for DDS discovery anew."""
    cache = node.__dict__.setdefault("_scanbot_lifecycle_clients", {})
    cli = cache.get(service)
    if cli is None:
        cli = cache[service] = node.create_client(srv_type, service)
    return cli


def _endpoints(node, service: str) -> str:
    """What the asking node's graph holds for ``service``'s DDS topics: the servers' request
    readers and reply writers (a client is ready only when both counts are equal and non-zero,
    rmw_fastrtps), by node — for the timeout message."""
    try:
        out = []
        for kind, topic, get in (
            ("request readers", f"rq{service}Request", node.get_subscriptions_info_by_topic),
            ("reply writers", f"rr{service}Reply", node.get_publishers_info_by_topic),
        ):
            infos = get(topic, no_mangle=True)
            names = ", ".join(
                sorted(f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos)
            )
            out.append(f"{kind} {len(infos)} ({names})")
        nodes = sorted(f"{ns.rstrip('/')}/{n}" for n, ns in node.get_node_names_and_namespaces())
        return "; ".join(out) + f"; nodes seen: {', '.join(nodes)}"
    except Exception as exc:  # noqa: BLE001 - a diagnostic must not hide the timeout
        return f"(graph not readable: {exc!r})"


def _call(node, srv_type, service: str, request, spin_until, timeout: float,
          resend: bool = True, resend_s: float | None = None):  # fmt: skip
    """The service's answer to ``request``; an unanswered request is sent again every
    ``resend_s`` (``resend``, for idempotent requests) or the call gives up after ``resend_s``
    and returns None (the caller checks what happened)."""
    import time

    resend_s = RESEND_S if resend_s is None else resend_s
    cli = _client(node, srv_type, service)
    deadline = time.monotonic() + timeout
    if not spin_until(cli.service_is_ready, timeout):
        seen = sorted(n for n, _ in node.get_service_names_and_types() if "state" in n)
        raise TimeoutError(f"no {service} within {timeout:.0f} s (is the node running, "
                           "on this domain, and a managed node?); state services seen: "
                           f"{', '.join(seen) or 'none'}; {_endpoints(node, service)}")  # fmt: skip
    while True:
        left = deadline - time.monotonic()
        fut = cli.call_async(request)
        if spin_until(fut.done, max(0.0, min(resend_s, left))) and fut.result() is not None:
            return fut.result()
        cli.remove_pending_request(fut)
        if not resend:
            return None
        if time.monotonic() >= deadline:
            raise TimeoutError(f"{service}: no answer within {timeout:.0f} s")


def lifecycle_state(node, target: str, spin_until,
                    timeout: float = DEFAULT_TIMEOUT_S) -> str:  # fmt: skip
    """``/<target>/get_state``'s label (``unconfigured``, ``inactive``, ``active``, ...),
    asked from ``node``; ``spin_until(cond, timeout)`` spins an executor holding ``node``."""
    from lifecycle_msgs.srv import GetState

    res = _call(node, GetState, f"/{target}/get_state", GetState.Request(), spin_until, timeout)
    return res.current_state.label


def lifecycle_transition(
    node, target: str, transition: str, spin_until, timeout: float = DEFAULT_TIMEOUT_S
) -> bool:
    """Ask ``/<target>/change_state`` for ``transition`` (one of :data:`TRANSITIONS`);
    returns the service's ``success`` (False: the state has no such transition, or the
    node's callback failed). A request left unanswered is not blindly repeated (a second
    ``deactivate`` would fail on the already inactive node): the state is asked, and the
    request sent again only while the node is still where it started."""
    import time

    from lifecycle_msgs.srv import ChangeState

    _transition_id(transition, "")  # a bad name fails before anything is sent
    deadline = time.monotonic() + timeout
    start = lifecycle_state(node, target, spin_until, timeout)
    req = ChangeState.Request()
    req.transition.id = _transition_id(transition, start)
    service = f"/{target}/change_state"
    while True:
        left = deadline - time.monotonic()
        res = _call(node, ChangeState, service, req, spin_until,
                    max(left, 0.1), resend=False, resend_s=min(TRANSITION_WAIT_S, left))  # fmt: skip
        if res is not None:
            return bool(res.success)
        now = lifecycle_state(node, target, spin_until, max(deadline - time.monotonic(), 0.1))
        while now not in PRIMARY_STATES and time.monotonic() < deadline:  # still in transition
            spin_until(lambda: False, 0.2)
            now = lifecycle_state(node, target, spin_until, max(deadline - time.monotonic(), 0.1))
        if now != start and now in PRIMARY_STATES:  # done (its answer was lost)
            return now == TARGET_STATE[transition]
        if time.monotonic() >= deadline:
            raise TimeoutError(f"{service}: no answer within {timeout:.0f} s")
