"""`lifecycle nodes | get | list | set` (lifecycle_msgs), as ros2cli prints them."""
from __future__ import annotations

from capsule_graph import exits

from .graph import BadInput, Refused, Ros, full_node_name

# --- lifecycle ---------------------------------------------------------------------------------

def _lifecycle_service(ros: Ros, a, suffix: str) -> str:
    ns, name = ros.find_node(a.node, a.timeout)
    full = full_node_name(ns, name)
    service = f"{full}/{suffix}"
    if not ros.wait_for(lambda: service in ros.services(), a.timeout):
        raise BadInput(f"node {full} is not a lifecycle node ({service} not found)")
    return service


def lifecycle_nodes(ros: Ros, a) -> int:
    services = ros.settle(a.spin_time, ros.services)
    nodes = sorted(s[: -len("/get_state")] for s, t in services.items()
                   if s.endswith("/get_state") and "lifecycle_msgs/srv/GetState" in t)
    for n in nodes:
        print(n)
    return exits.OK


def _state(ros: Ros, a):
    from lifecycle_msgs.srv import GetState
    return ros.call(GetState, _lifecycle_service(ros, a, "get_state"), GetState.Request(), a.timeout).current_state


def _transitions(ros: Ros, a, all_: bool = False):
    from lifecycle_msgs.srv import GetAvailableTransitions
    suffix = "get_transition_graph" if all_ else "get_available_transitions"
    srv = _lifecycle_service(ros, a, suffix)
    return list(ros.call(GetAvailableTransitions, srv, GetAvailableTransitions.Request(), a.timeout).available_transitions)


def lifecycle_get(ros: Ros, a) -> int:
    s = _state(ros, a)
    print(f"{s.label} [{s.id}]")
    return exits.OK


def lifecycle_list(ros: Ros, a) -> int:
    for t in _transitions(ros, a, a.all):
        print(f"- {t.transition.label} [{t.transition.id}]\n\tStart: {t.start_state.label}\n\tGoal: {t.goal_state.label}")
    return exits.OK


def lifecycle_set(ros: Ros, a) -> int:
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    available = _transitions(ros, a)
    want = a.transition.strip()
    match = [t for t in available if t.transition.label == want or (want.isdigit() and t.transition.id == int(want))]
    if not match:
        state = _state(ros, a)
        offer = ", ".join(f"{t.transition.label} [{t.transition.id}]" for t in available) or "none"
        raise BadInput(f"transition {want!r} is not available in state {state.label} [{state.id}]; available: {offer}")
    t = match[0].transition
    srv = _lifecycle_service(ros, a, "change_state")
    resp = ros.call(ChangeState, srv, ChangeState.Request(transition=Transition(id=t.id, label=t.label)), a.timeout)
    if not resp.success:
        raise Refused("Transitioning failed")
    print("Transitioning successful")
    return exits.OK


