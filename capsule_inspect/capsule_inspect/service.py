"""`service list | type | call`, request and response as YAML."""
from __future__ import annotations

from capsule_graph import exits

from .convert import to_dict, to_yaml
from .graph import Ros, absolute, build, check_type, hidden, lookup, yaml_arg

# --- service -----------------------------------------------------------------------------------

def service_list(ros: Ros, a) -> int:
    ros.settle(a.spin_time, lambda: (ros.services(), ros.nodes()))
    services = ros.services()
    names = sorted(n for n in services if a.include_hidden_services or not hidden(n))
    if a.count_services:
        print(len(names))
        return exits.OK
    for n in names:
        print(f"{n} [{', '.join(services[n])}]" if a.show_types else n)
    return exits.OK


def service_type(ros: Ros, a) -> int:
    name = absolute(a.service, "service")
    for t in ros.find_service(name, a.timeout):
        print(t)
    return exits.OK


def service_call(ros: Ros, a) -> int:
    name = absolute(a.service, "service")
    cls = lookup(a.type, "srv")
    data = yaml_arg(a.values, "request")
    now = lambda: ros.node.get_clock().now().to_msg()  # noqa: E731
    request = build(cls.Request, data, now=now)
    types = ros.find_service(name, a.timeout)
    check_type(a.type, types, "service", name, "srv")
    print(f"requester: making request: {request!r}\n", flush=True)
    response = ros.call(cls, name, request, a.timeout)
    print("response:")
    print(to_yaml(to_dict(response)), end="", flush=True)
    return exits.OK


