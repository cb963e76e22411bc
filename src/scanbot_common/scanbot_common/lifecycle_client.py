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


def _client(node, srv_type, service: str):
    """The node's client for ``service``, created once and kept on the node (destroyed with
    it): creating one per call made every call wait for DDS discovery anew."""
    cache = node.__dict__.setdefault("_scanbot_lifecycle_clients", {})
    cli = cache.get(service)
    if cli is None:
        cli = cache[service] = node.create_client(srv_type, service)
    return cli


def _call(node, srv_type, service: str, request, spin_until, timeout: float):
    cli = _client(node, srv_type, service)
    if not spin_until(cli.service_is_ready, timeout):
        raise TimeoutError(f"no {service} within {timeout:.0f} s (is the node running, "
                           "on this domain, and a managed node?)")  # fmt: skip
    fut = cli.call_async(request)
    if not spin_until(fut.done, timeout) or fut.result() is None:
        cli.remove_pending_request(fut)
        raise TimeoutError(f"{service}: no answer within {timeout:.0f} s")
    return fut.result()


def lifecycle_state(node, target: str, spin_until,
                    timeout: float = DEFAULT_TIMEOUT_S) -> str:  # fmt: skip
    """``/<target>/get_state``'s label (``unconfigured``, ``inactive``, ``active``, ...),
    asked from ``node``; ``spin_until(cond, timeout)`` spins an executor holding ``node``."""
    from lifecycle_msgs.srv import GetState

    res = _call(node, GetState, f"/{target}/get_state", GetState.Request(), spin_until, timeout)
    return res.current_state.label


def lifecycle_transition(node, target: str, transition: str, spin_until,
                         timeout: float = DEFAULT_TIMEOUT_S) -> bool:  # fmt: skip
    """Ask ``/<target>/change_state`` for ``transition`` (one of :data:`TRANSITIONS`);
    returns the service's ``success`` (False: the state has no such transition, or the
    node's callback failed)."""
    from lifecycle_msgs.srv import ChangeState

    state = lifecycle_state(node, target, spin_until, timeout) if transition == "shutdown" else ""
    req = ChangeState.Request()
    req.transition.id = _transition_id(transition, state)
    res = _call(node, ChangeState, f"/{target}/change_state", req, spin_until, timeout)
    return bool(res.success)
