"""One commander for a coil driver (issue 23, case 8): which /coil/command messages the driver
obeys when more than one process publishes that topic, without ROS (the endpoints in ros.py
and node.py feed it what rclpy tells them of each message).

rclpy's message info has no publisher GID (Jazzy: source and received timestamps and the
writer's publication sequence number only), so a message is tied to its writer this way:
- while one writer is matched on our reader, every message is that writer's: it is the
  commander (the first matched commander; also the next one after a commander left);
- while more are matched, a message continues the commander's stream only if its writer
  sequence number follows the commander's last one (DDS numbers each writer's samples 1, 2, 3,
  ..., delivered in order by a RELIABLE reader; a KEEP_LAST writer may skip a few, hence
  `WINDOW`) and, for a commander whose own `seq` field counts with its writer (every suite
  node: seq 0, 1, 2, ...), the two differ by the commander's offset. Any other message is
  refused and counted: a later writer's numbers lag behind, a burst's `seq` fields do not
  keep the offset, `topic pub` sends one `seq` throughout.
The names shown for an intruder are the graph's (node names of the other publishers).

Known limit: two suite controllers started at the same moment both count seq from 0 with the
same offset; then those of the second one's messages that fall in the window are admitted. The graph still shows both and the
refusals that did happen name them.
"""
from __future__ import annotations

from dataclasses import dataclass, field

UNKNOWN = "_NODE_NAME_UNKNOWN_"   # rmw's node name before discovery has it
UNNAMED = "a node not named yet"
# how far the commander's writer sequence number may jump between two messages we receive:
# an assumption (not measured): a KEEP_LAST 10 writer whose reader fell behind skips at most
# about its depth per burst; a controller sends one command per 20 ms of model time
WINDOW = 64


@dataclass
class CommanderGate:
    """Admits the commander's messages, refuses and counts every other one."""

    commander: str = ""        # the commander's node, as the graph names it ("" unknown)
    last_seq: int | None = None   # the commander's last writer sequence number taken
    offset: int | None = None  # writer sequence number - message seq of its last message taken
    counting: bool = False     # its message seq counts with its writer (a suite node: seq 0, 1, 2, ...)
    refused: int = 0            # messages refused as not the commander's
    intruders: dict[str, int] = field(default_factory=dict)   # graph name -> refused while it was there
    new_lock: bool = False      # the last message admitted locked onto a writer not seen before
    _banned: tuple[int, int | None, bool] | None = None  # after a take-over: the former commander's stream

    def _follows(self, last: int, offset: int | None, counting: bool, pub_seq: int, seq: int) -> bool:
        return last < pub_seq <= last + WINDOW and (not counting or pub_seq - seq == offset)

    def admit(self, pub_seq: int | None, seq: int, writers: int) -> bool:
        """True if the message (its writer's sequence number, its own `seq` field, the writers
        matched on our reader now) is the commander's; the first message locks onto its writer."""
        self.new_lock = False
        if pub_seq is None:   # an rmw without sequence numbers: only the writer count is known
            return writers <= 1
        if self._banned is not None and self._follows(*self._banned, pub_seq, seq):
            # the former commander, still publishing after a take-over (also while the new one's
            # writer has not matched our reader yet: it must not lock again meanwhile)
            self._banned = (pub_seq, pub_seq - seq, self._banned[2])
            self.refused += 1
            return False
        if self.last_seq is None or writers <= 1:
            # alone on the topic: certainly this writer's (a new one, or the one left after the commander went)
            self.new_lock = self.last_seq is None or not self._follows(self.last_seq, self.offset, self.counting,
                                                                       pub_seq, seq)
            self._take(pub_seq, seq, fresh=self.new_lock)
            return True
        if self._follows(self.last_seq, self.offset, self.counting, pub_seq, seq):
            self._take(pub_seq, seq, fresh=False)
            return True
        self.refused += 1
        return False

    def _take(self, pub_seq: int, seq: int, fresh: bool) -> None:
        offset = pub_seq - seq
        self.counting = not fresh and offset == self.offset
        self.last_seq, self.offset = pub_seq, offset

    def locked(self) -> bool:
        return self.last_seq is not None

    def take_over(self) -> str:
        """A user asked to command instead of the present commander: its stream is refused from
        now on, and the next other writer becomes the commander. Returns the former one's name."""
        former = self.commander
        if self.last_seq is not None:
            self._banned, self.last_seq = (self.last_seq, self.offset, self.counting), None
        self.commander, self.offset, self.counting = "", None, False
        return former

    def note(self, names: list[str]) -> list[str]:
        """The graph's other publishers while messages were refused: counted per name; returns
        those not seen before (to be said once)."""
        new = [n for n in names if n not in self.intruders]
        for n in names:
            self.intruders[n] = self.intruders.get(n, 0) + 1
        return new

    def refusal(self, names: list[str]) -> str:
        """The reason a refused message gets (`last_refusal` of the driver's status)."""
        who = ", ".join(names) or "a publisher that has left the graph"
        return (f"not the commander: /coil/command from {who} refused; the driver obeys "
                f"{self.commander or 'the first matched commander'} (one commander at a time; "
                "./capsule topic pub --take-over to replace it)")


def take_over_message(former: str) -> str:
    """The answer of <ns>/take_over (std_srvs/Trigger)."""
    return (f"the commander {former or '(none yet)'} is refused from now on; the next other publisher "
            "of /coil/command commands")


def refuse(driver, reason: str) -> None:
    """Count a command refused before it reached `driver` (not its commander's) as the driver
    counts its own refusals (CoilDriverBase.refused / last_refusal, what /coil/status reports).
    Here rather than a method of the contract: contract.py is an input of the crossing map's
    hash, and a change there marks the shipped map stale."""
    driver.refused += 1
    driver.last_refusal = reason


class CommandAdmission:
    """The gate on a node's /coil/command subscription: `check(msg_info)` is None for the
    commander's message, else the refusal reason. Names come from the node's graph (looked up
    when a new writer locks, and at most every `GRAPH_PERIOD` s of wall time while refusing),
    so the per-message cost is two counters. `say` gets one line per new intruder."""

    GRAPH_PERIOD = 0.5

    def __init__(self, node, sub, say) -> None:
        self.node, self.sub, self.say = node, sub, say
        self.gate = CommanderGate()
        self._gid: bytes | None = None
        self._former: bytes | None = None   # the commander a take-over replaced
        self._names: list[str] = []
        self._looked = -1e9

    def serve(self, namespace: str = "", log=None) -> None:
        """The node's `<namespace>/commander` (who commands now; success false: nobody yet) and
        `<namespace>/take_over` (the commander is refused from now on), std_srvs/Trigger: one
        pair for the driver node and the simulator's in-process coil alike."""
        from std_srvs.srv import Trigger

        def commander(_req, resp):
            who = self.commander_now()
            resp.success, resp.message = who is not None, who or ""
            return resp

        def take_over(_req, resp):
            resp.success, resp.message = True, take_over_message(self.take_over())
            if log is not None:
                log(f"take over: {resp.message}")
            return resp
        prefix = f"{namespace}/" if namespace else ""
        self.services = (self.node.create_service(Trigger, prefix + "take_over", take_over),
                         self.node.create_service(Trigger, prefix + "commander", commander))

    def _graph(self) -> list[tuple[str, bytes]]:
        """(node, writer GID) of each publisher; a node discovery has not named yet is "" (the
        graph gives a participant's endpoints before its node names)."""
        out = []
        for i in self.node.get_publishers_info_by_topic(self.sub.topic_name):
            name = f"{i.node_namespace.rstrip('/')}/{i.node_name}"
            out.append(("" if UNKNOWN in name else name, bytes(i.endpoint_gid)))
        return out

    def check(self, info: dict, seq: int, now: float) -> str | None:
        g = self.gate
        if g.admit(info.get("publication_sequence_number"), seq, self.sub.get_publisher_count()):
            if g.new_lock:   # the commander is the one writer, or the one beside a replaced one
                pubs = [p for p in self._graph() if p[1] != self._former]
                self._gid = pubs[0][1] if len(pubs) == 1 else None
                g.commander = pubs[0][0] if len(pubs) == 1 else ""
            elif not g.commander and self._gid is not None and now - self._looked >= self.GRAPH_PERIOD:
                self._looked = now
                g.commander = next((n for n, gid in self._graph() if gid == self._gid), "")
            return None
        if now - self._looked >= self.GRAPH_PERIOD:
            self._looked = now
            self._names = [n or UNNAMED for n, gid in self._graph() if gid != self._gid]
        for n in g.note([n for n in self._names if n != UNNAMED]):
            self.say(f"INTRUDER: {n} publishes /coil/command beside the commander "
                     f"{g.commander or '(the first matched)'}: its commands are refused and counted")
        return g.refusal(self._names)

    def commander_now(self) -> str | None:
        """The commander while its writer (or any) is still matched on our reader, else None:
        what <ns>/commander answers (a client's check before it publishes)."""
        if not self.gate.locked() or self.sub.get_publisher_count() == 0:
            return None
        return self.gate.commander or "a commander not named yet"

    def take_over(self) -> str:
        former = self.gate.take_over()
        self._former, self._gid = self._gid, None
        return former

    def account(self) -> dict:
        """The gate's account for the node's SUMMARY line (capsule_graph.log.FIELDS)."""
        g = self.gate
        return {"commander": g.commander, "commands_refused": g.refused, "intruders": dict(g.intruders)}

    def summary(self) -> str:
        g = self.gate
        who = ", ".join(f"{n} ({k})" for n, k in g.intruders.items())
        return (f"commander {g.commander or 'none'}; {g.refused} command(s) refused as not the commander's"
                + (f", while these also published /coil/command: {who}" if who else ""))
