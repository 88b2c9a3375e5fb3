"""`node list | info`, with ros2cli's output."""
from __future__ import annotations

import re

from capsule_graph import exits

from .graph import Ros, full_node_name, hidden

# --- node --------------------------------------------------------------------------------------

def node_list(ros: Ros, a) -> int:
    nodes = ros.settle(a.spin_time, ros.nodes)
    names = sorted({full_node_name(ns, n) for ns, n in nodes if a.all or not hidden(full_node_name(ns, n))})
    if a.count_nodes:
        print(len(names))
        return exits.OK
    for n in names:
        print(n)
    return exits.OK


def node_info(ros: Ros, a) -> int:
    ns, name = ros.find_node(a.node, a.timeout)
    n = ros.node

    def snapshot():
        return (sorted(map(tuple, n.get_subscriber_names_and_types_by_node(name, ns))),
                sorted(map(tuple, n.get_publisher_names_and_types_by_node(name, ns))),
                sorted(map(tuple, n.get_service_names_and_types_by_node(name, ns))),
                sorted(map(tuple, n.get_client_names_and_types_by_node(name, ns))))
    ros.settle(min(a.spin_time, 0.5), lambda: repr(snapshot()))  # one participant: all at once
    subs, pubs, srvs, clis = snapshot()

    def split_actions(entries):
        plain, actions = [], {}
        for topic, types in entries:
            m = re.fullmatch(r"(.*)/_action/(send_goal|cancel_goal|get_result|feedback|status)", topic)
            if m:
                t = types[0].rsplit("_", 1)[0].replace("/srv/", "/action/").replace("/msg/", "/action/")
                if m.group(2) == "send_goal":
                    actions[m.group(1)] = t
            elif a.include_hidden or not hidden(topic):
                plain.append((topic, types))
        return plain, sorted(actions.items())
    subs, _ = split_actions(subs)
    pubs, _ = split_actions(pubs)
    srvs, action_servers = split_actions(srvs)
    clis, action_clients = split_actions(clis)
    print(full_node_name(ns, name))
    for title, entries in (("Subscribers", subs), ("Publishers", pubs), ("Service Servers", srvs),
                           ("Service Clients", clis)):
        print(f"  {title}:")
        for topic, types in entries:
            print(f"    {topic}: {', '.join(types)}")
    for title, entries in (("Action Servers", action_servers), ("Action Clients", action_clients)):
        print(f"  {title}:")
        for topic, t in entries:
            print(f"    {topic}: {t}")
    return exits.OK


