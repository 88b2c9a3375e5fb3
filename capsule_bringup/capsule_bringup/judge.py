"""The judgement of a run, and nothing else: from how each child ended, the closing SUMMARY line
each one printed (capsule_graph.log.FIELDS) and what the bag holds, whether the run passed and,
if not, every reason, the cause first.

`./capsule demo` (demo.py) and the launch (plan.RunWatch, launching.py) judge by `judge`. It is
pure (no ROS, no files, no clock): tests/test_run_judge.py holds it to each case from
hand-written summaries. What the children say in their logs is for people; the judgement reads
only exit codes, the SUMMARY fields and the bag check.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from capsule_graph.log import SENT_FIELDS

from .supervisor import describe_exit


@dataclass(frozen=True)
class Ended:
    """How one child's process ended, as the supervisor (or launch) saw it.

    returncode: None while it still runs. t: seconds after the run's start.
    asked: the run asked it to stop (or was already ending) before it ended.
    ends_run: its exit with code 0 is the run's normal end (the simulator's duration).
    tail: its last lines of output, shown with its failure (for a reader, never parsed).
    """

    name: str
    role: str = "producer"
    returncode: int | None = None
    t: float | None = None
    pid: int | None = None
    asked: bool = False
    ends_run: bool = False
    tail: str = ""

    def text(self) -> str:
        """`control (pid 12) killed by SIGKILL 3.2 s after the start`."""
        pid = f" (pid {self.pid})" if self.pid is not None else ""
        when = f" {self.t:.1f} s after the start" if self.t is not None else ""
        return f"{self.name}{pid} {describe_exit(self.returncode)}{when}"

    def with_tail(self, text: str) -> str:
        return f"{text} (last output:\n{self.tail})" if self.tail else text


@dataclass(frozen=True)
class BagCheck:
    """What the run's bag holds (capsule_bringup.runbag.read_bag reads it).

    error: why the bag could not be read ("" when it could).
    lossless, problems: the sequence check over every topic the run requires, and its findings.
    counts: messages per topic with a sequence counter.
    model_time: the last recorded state's model time [s]; applied_until: the end of the last
    /coil/applied piece on record [s] (None: none recorded).
    """

    error: str = ""
    lossless: bool = True
    problems: tuple[str, ...] = ()
    counts: dict[str, int] = field(default_factory=dict)
    model_time: float | None = None
    applied_until: float | None = None


@dataclass(frozen=True)
class Outcome:
    """The run judged: ok, or `problems` (the cause first; `error` is that first one)."""

    problems: tuple[str, ...]
    intruders: tuple[str, ...] = ()           # other publishers of /coil/command, by name
    commands_refused: int | None = None       # refused as not the commander's (None: no driver account)
    zero_force_chunks: int | None = None      # from the simulator's account (None: none)
    observers_ended: tuple[str, ...] = ()     # observers that ended on their own, how and when
    sent: dict[str, int] = field(default_factory=dict)   # per topic, what the children say they sent

    @property
    def ok(self) -> bool:
        return not self.problems

    @property
    def error(self) -> str | None:
        return self.problems[0] if self.problems else None


def judge(ends: list[Ended], summaries: dict[str, dict], bag: BagCheck | None = None, *,
          frozen: list[tuple[str, str]] | tuple = (), stuck: list[str] | tuple = (),
          interrupted: str | None = None, lapsed: list[tuple[str, str]] | tuple = (),
          external_coil: bool = False) -> Outcome:
    """The run's outcome.

    ends: every child, in start order; summaries: child name -> its SUMMARY fields; bag: None
    when the bag was not checked (a launch's account before its end). frozen: (child, why) of
    each part found frozen (the supervisor's liveliness watch, in the order found); stuck: what the
    supervisor itself saw go wrong (a child that never said it was ready, a run over its wall
    budget); interrupted: the signal or request that cut the run short; lapsed: (child, why) of
    each part whose liveliness lapsed after the run's stop had begun (said after the
    interruption, which came first and is the cause).

    Problems, cause first: frozen parts; the supervisor's own findings; a second publisher on the
    domain (CONFLICT: another run); required children that ended on their own (the run's end
    child with code 0 aside), by exit time; the interruption; lapses after the stop began; a
    second commander; children that
    failed when stopped; the bag (unreadable, a sequence gap, fewer messages on a topic than the children's
    SUMMARY lines say they sent: capsule_graph.log.SENT_FIELDS); with a driver node, force the
    driver did not apply (zero-force chunks, pieces missing on record); a driver fault before the
    run's end.
    """
    problems: list[str] = [*(why for _, why in frozen), *stuck]
    killed = {name for name, _ in frozen}     # killed by the supervisor for it: already said
    # another run on the domain: the cause of whatever exit it led to (a simulator's exit 1)
    problems += [s["conflict"] for e in ends if (s := summaries.get(e.name)) and s.get("conflict")]
    gone = sorted((e for e in ends if e.returncode is not None and not e.asked and e.role != "observer"
                   and not (e.ends_run and e.returncode == 0) and e.name not in killed),
                  key=lambda e: e.t if e.t is not None else 0.0)
    problems += [e.with_tail(e.text()) for e in gone]
    if interrupted:
        problems.append(f"interrupted by {interrupted}")
    problems += [f"{why} (after the run's stop had begun)" for _, why in lapsed]
    # the coil's commander gate (the simulator's in-process coil, or the driver node)
    gates = [s for e in ends if (s := summaries.get(e.name)) and "commands_refused" in s]
    intruders = sorted({n for s in gates for n in s.get("intruders") or {}})
    refused = sum(int(s["commands_refused"]) for s in gates) if gates else None
    if intruders:
        commander = next((s["commander"] for s in gates if s.get("commander")), "")
        problems.append(f"a second commander on /coil/command: {', '.join(intruders)} published beside the "
                        f"commander {commander or '(the first matched)'}; {refused} command(s) refused")
    problems += [e.with_tail(f"{e.text()} when stopped") for e in ends
                 if e.asked and e.returncode not in (0, None) and e.role != "observer" and e.name not in killed]
    end = next((e for e in ends if e.ends_run), None)
    sim = summaries.get(end.name) if end is not None else None
    sent = _sent([s for e in ends if (s := summaries.get(e.name))])
    if bag is not None:
        problems += _bag_problems(bag, sent, sim is not None)
    problems += _driver_faults([s for e in ends if (s := summaries.get(e.name))], sim)
    zero = int(sim["zero_force_chunks"]) if sim is not None and "zero_force_chunks" in sim else None
    if external_coil and zero:
        since = sim.get("zero_force_from") if sim is not None else None
        problems.append(f"the simulator integrated {zero} chunk(s) at zero force"
                        + (f" from t = {since:.6g} s" if since is not None else "")
                        + ": the driver node's pieces did not come within its watchdog horizon")
    if external_coil and bag is not None and not bag.error and bag.model_time is not None and \
            (bag.applied_until is None or bag.applied_until < bag.model_time - 1e-9):
        problems.append(f"/coil/applied on record ends at t = {bag.applied_until} s, the run at "
                        f"{bag.model_time:g} s: the driver's last pieces are not in the bag")
    observers = sorted((e for e in ends if e.role == "observer" and e.returncode is not None and not e.asked),
                       key=lambda e: e.t if e.t is not None else 0.0)
    return Outcome(tuple(dict.fromkeys(problems)), tuple(intruders), refused, zero,
                   tuple(e.text() for e in observers), sent)


def _driver_faults(accounts: list[dict], sim: dict | None) -> list[str]:
    """A coil driver that faulted before the run's last model time (the controller's SUMMARY:
    driver_faults): the coil stopped driving mid-run (a watchdog that saw no command in time,
    a device fault), so the rest of the run is not the closed loop it claims to be. A fault at
    the run's end (the simulator stopped, an external driver's watchdog then fires) is its stop."""
    end = sim.get("model_time") if sim is not None else None
    out = []
    for s in accounts:
        for t, reason in s.get("driver_faults") or ():
            if end is None or t is None or t < end - 1e-9:
                at = f"t = {t:.3f} s" if t is not None else "the start"
                out.append(f"the coil driver faulted at {at}" + (f" of the run's {end:g} s" if end is not None else "")
                           + f" ({reason}): the coil stopped driving mid-run")
    return out


def _sent(accounts: list[dict]) -> dict[str, int]:
    """Messages per topic, as the children's SUMMARY lines say they sent them (SENT_FIELDS)."""
    sent: dict[str, int] = {}
    for s in accounts:
        for name, topics in SENT_FIELDS.items():
            for t in topics if isinstance(s.get(name), int) else ():
                sent[t] = sent.get(t, 0) + s[name]
    return sent


def _bag_problems(bag: BagCheck, sent: dict[str, int], sim_said: bool) -> list[str]:
    if bag.error:
        return [bag.error]
    out = [] if bag.lossless else ["the recorded bag fails its sequence check: " + "; ".join(bag.problems)]
    if not sim_said:
        out.append("the simulator left no SUMMARY line: what it sent is unknown")
    # every message a child sent is in the bag: a lost tail leaves no gap to see (more than sent:
    # a process outside the run published too, e.g. a second commander)
    short = {t: (bag.counts.get(t, 0), n) for t, n in sent.items() if bag.counts.get(t, 0) < n}
    if short:
        out.append("the bag does not hold every message the run's nodes sent: "
                   + ", ".join(f"{t} {got} of {n}" for t, (got, n) in short.items()))
    return out
