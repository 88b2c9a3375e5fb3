"""The simulator's loop, without ROS: chunks of model time integrated one ahead of what is
published, real-time pacing, pause/step/reset requests, the fast-mode lead over commanding
clients, the excitation pieces of a driver running as its own node, and the run's statistics.

The graph side is a `Port` (the simulator node implements it; tests use a recording one): the
loop asks it to publish a chunk's messages in model-time order and to hand queued commands to
the driver, and tells it when the run is over. Threads: the loop runs on the simulation thread
and owns the runner and the driver; the port's callbacks only queue (`submit`, `add_pieces`,
`notify`) and wake it. Pause, step, reset and stop take effect between chunks, so a batch always
covers a whole chunk and every per-sample state lies in a published batch.
"""
from __future__ import annotations

import math
import threading
import time
from typing import Any, Callable, Protocol

import numpy as np

from capsule_coil.contract import Piece
from capsule_graph.log import summary
from capsule_graph.request import Request

from capsule_graph import exits

from .external_coil import ChunkPieces, chunk_pieces, take_pieces
from .pacing import Pacer
from .sim_config import PARAMETERS, SimConfig, build_config
from .sim_runner import Chunk, SimRunner


class SimRequest(Request):
    """A sim/* request (pause, step, reset) handed to the loop, answered (ok, message,
    model_time). The node's service callbacks are coroutines that await it (capsule_graph.request)."""

    def __init__(self, kind: str, **args: Any) -> None:
        super().__init__(kind, **args)
        self.result = self.busy = (False, "simulator busy: request not handled in time", 0.0)

    def finish(self, ok: bool, message: str, model_time: float) -> bool:  # type: ignore[override]
        return self._answer((ok, message, model_time))

    @property
    def ok(self) -> bool:
        return self.result[0]

    @property
    def message(self) -> str:
        return self.result[1]

    @property
    def model_time(self) -> float:
        return self.result[2]


class Port(Protocol):
    """What the loop needs of the graph (implemented by capsule_sim.sim_node.SimNode)."""

    def ready(self) -> bool: ...                      # bring-up done (subscribers, driver node); False: do not run
    def wants_state(self) -> bool: ...                # a subscriber takes per-sample /capsule/state
    def start_chunk(self, chunk: Chunk, idx: np.ndarray) -> None: ...   # states of samples idx follow
    def state(self, n: int, seq: int) -> None: ...    # the n-th of those, with its state sequence number
    def clock(self, t: float) -> None: ...
    def end_chunk(self, chunk: Chunk) -> tuple[int, int]: ...   # batch, events, applied: (batches, events) sent
    def status(self, driver: Any, t: float) -> None: ...        # the driver's status
    def apply_pending(self, driver: Any) -> bool: ...           # queued commands/transitions; True: a transition
    def pending(self) -> bool: ...
    def cancel_pending(self, why: str, driver: Any) -> None: ...
    def client(self) -> tuple[float, float]: ...      # newest command stamp [s] and its wall arrival time
    def conflict(self) -> bool: ...                   # True: the run must end (another run on the domain)
    def finish(self, drain: bool) -> None: ...        # drain the lossless publishers
    def account(self) -> dict[str, Any]: ...          # the graph side's SUMMARY fields (conflict, commander gate)


CLOCK_RESEND = 0.1   # [s wall] /clock sent again while an external driver's pieces are late (_external_pieces)


class SimLoop:
    """The run: `run()` on the simulation thread until the duration, a stop or an error."""

    def __init__(self, config: SimConfig, port: Port, log: Callable[[str], None] = print,
                 runner: SimRunner | None = None) -> None:
        self.config = c = config
        self.port = port
        self.log = log
        self.runner = runner if runner is not None else SimRunner(c)
        self.external = c.external
        self.pacer = Pacer(c["real_time_factor"])
        self.fast = c["fast"]
        self.paused = c["start_paused"]
        self.stop_requested = threading.Event()
        self.drain = True
        self.exit_code = exits.OK
        self.wake = threading.Condition()
        self._requests: list[SimRequest] = []   # queued for the simulation thread
        self._taken: list[SimRequest] = []      # taken by it, being handled
        self._closed = False                    # the simulation thread has ended
        self._in_flight = 0                     # sim/* calls not yet answered (executor thread only)
        self._pieces: list[Piece] = []          # external: received from /coil/applied, not yet integrated
        self._starved = False                   # external: integrating with zero force (no pieces in time)
        self.applied_until: float | None = None  # end of the last driver piece integrated
        self.zero_force_from: float | None = None   # where the first chunk at zero force began
        self._ahead: Chunk | None = None        # integrated, not yet published
        self._left_behind = math.nan            # fast mode: the command stamp of a client waited out
        self._next_status = 0.0
        self.counts = {"state": 0, "batch": 0, "events": 0, "clock": 0, "late": 0, "blocked": 0, "dropped": 0,
                       "zero_force": 0}
        self.timing = {k: 0.0 for k in ("integrate", "build_batch", "publish_batch", "wait_client")}
        self.t_start = time.perf_counter()

    # --- from other threads ----------------------------------------------------------------
    def notify(self) -> None:
        with self.wake:
            self.wake.notify_all()

    def request_stop(self, drain: bool = True) -> None:
        self.drain = self.drain and drain
        self.stop_requested.set()
        self.notify()

    def fail(self) -> None:
        """The run ends as failed (a required subscriber given up, a conflict)."""
        self.exit_code = exits.FAILED

    def add_pieces(self, pieces: list[Piece]) -> None:
        """coil.driver external: pieces the driver node published, in its order."""
        with self.wake:
            self._pieces.extend(pieces)
            self.wake.notify_all()

    def submit(self, req: SimRequest, timeout: float = 30.0, wake: Callable[[], None] | None = None) -> SimRequest:
        """Hand `req` to the simulation thread; the caller awaits the returned request. After
        the simulation thread has stopped, answered at once (refused)."""
        req.timeout = timeout
        if wake is not None:
            req.wake = wake
        req.withdraw = self._withdraw
        with self.wake:
            closed = self._closed
            if not closed:
                self._requests.append(req)
                self.wake.notify_all()
        if closed:
            self._refuse_stopped(req)
        return req

    async def ask(self, req: SimRequest, timeout: float = 30.0, wake: Callable[[], None] | None = None) -> SimRequest:
        """Submit and await; counted while unanswered (the response is sent right after)."""
        self._in_flight += 1
        try:
            return await self.submit(req, timeout, wake)
        finally:
            self._in_flight -= 1

    def unanswered(self) -> int:
        """Service calls whose coroutine has not returned its response yet."""
        return self._in_flight

    def _withdraw(self, req: Request) -> bool:
        with self.wake:
            if req in self._requests:
                self._requests.remove(req)   # type: ignore[arg-type]
                return True
            return False

    def _close_requests(self) -> None:
        """The simulation thread ends: every request still queued, or taken and not answered
        (an error mid-request), is answered as refused, so that no client waits for a reply
        that never comes."""
        with self.wake:
            self._closed = True
            reqs, self._requests = self._requests + self._taken, []
        for r in reqs:
            self._refuse_stopped(r)

    def _refuse_stopped(self, req: SimRequest) -> None:
        req.finish(False, f"simulator stopped at t = {self.runner.t:.6f} s", self.runner.t)

    # --- the simulation thread -------------------------------------------------------------
    def run(self) -> None:
        try:
            if not self.port.ready():
                return
            mode = "fast" if self.fast else f"real-time x{self.pacer.rtf:g}"
            self.log(f"running ({mode}, {len(self.config.folds)} fold(s), coil driver "
                     f"{'external (/coil/applied)' if self.external else self.runner.driver.name}, "
                     f"state {self.config['state_rate']:g} Hz, batch every {self.config.chunk * 1e3:g} ms)")
            self._loop()
        except Exception as exc:  # the node must not hang with a dead simulation thread
            self.log(f"simulation stopped by an error: {exc!r}")
            self.exit_code = exits.FAILED
            raise
        finally:
            self._close_requests()
            self.port.finish(self.drain)
            self._summary()

    def _loop(self) -> None:
        duration = self.config["duration"]
        while True:
            self._handle_requests()
            if self.stop_requested.is_set():
                self._play_ahead()  # computed, so published: a run never ends mid-chunk
                return
            if self.at_duration(self.runner.t) and self._ahead is None:
                self.log(f"duration {duration:g} s of model time reached")
                return
            if self.paused and self._ahead is None:
                self.pacer.restart()
                with self.wake:
                    if not self._requests and not self.stop_requested.is_set() and not self.port.pending():
                        self.wake.wait(0.1)
                continue
            chunk = self._ahead if self._ahead is not None else self._compute()
            self._ahead = None

            def compute_ahead() -> None:   # called by _play below, for this chunk
                if not self.paused and not self.stop_requested.is_set() and not self._request_pending() \
                        and not self.at_duration(chunk.t1):  # noqa: B023
                    self._ahead = self._compute()

            self._play(chunk, compute_ahead)

    def at_duration(self, t: float) -> bool:
        """Model time t is at the run's `duration` (0: none)."""
        duration = self.config["duration"]
        return bool(duration) and t >= duration - 1e-12

    def _play_ahead(self) -> None:
        if self._ahead is not None:
            chunk, self._ahead = self._ahead, None
            self._play(chunk, None)

    def _request_pending(self) -> bool:
        with self.wake:
            return any(r.kind in ("reset", "pause", "step") for r in self._requests)

    def _wait_for_clients(self) -> None:
        """Fast mode: a controller on sim time stamps its commands with the model time it has
        seen; do not integrate further than fast_max_lead beyond that, or the controller acts
        on a stale state and its watchdog sees silence it never made. A client whose stamps
        (its commands', its /controller/status': gate.follow_progress) stop advancing is waited
        for at most fast_lead_timeout (wall), then left behind until they advance again.

        The patience counts only wall time this loop spent waiting, from the later of the
        client's last advance and the start of this wait: time in which this process itself
        did not run (starved by a busy CPU, SIGSTOP) gave the client nothing to answer. Counted
        from the client's last advance alone, a simulator starved for fast_lead_timeout found
        its client 'silent' on resuming, ran ahead in fast mode by more than the driver's
        watchdog before the client's next command arrived, and the driver faulted (measured:
        a fast demo whose controller's last command was at 0.761 s of 3.5 s)."""
        lead, patience = self.config["fast_max_lead"], self.config["fast_lead_timeout"]
        if not self.fast or lead <= 0.0:
            return
        # the client cannot have seen more than the chunk before the one being published
        lead += 2 * self.config.chunk
        t0 = time.perf_counter()
        start = time.monotonic()
        with self.wake:
            while True:
                client_t, client_wall = self.port.client()
                if self.runner.t - client_t <= lead or client_t == self._left_behind \
                        or self.stop_requested.is_set() or self._requests:
                    break
                if time.monotonic() - max(client_wall, start) >= patience:
                    self._left_behind = client_t
                    self.log(f"fast mode: a commanding client silent at model time {client_t:.3f} s "
                             f"for {patience:g} s (wall) of waiting: left behind")
                    break
                self.wake.wait(0.01)
        self.timing["wait_client"] += time.perf_counter() - t0

    def _external_pieces(self, t1: float) -> list[Piece]:
        """The driver node's pieces from now to t1. Its clock is our /clock, so /clock = t1 goes
        out first and the driver answers with what it applied up to t1. Late pieces are waited
        for (nothing is invented) up to the driver's watchdog horizon of wall time, or until a
        stop; a chunk that then has none is integrated at zero force, counted (at a stop too)
        and said once in the log (external_coil.py decides what is integrated).

        While the pieces are late, /clock = t1 goes out again every CLOCK_RESEND s: a driver
        whose /clock reader matched our writer only after it was sent never got it (a VOLATILE
        reader gets nothing sent before its match; the driver's first chunk was integrated at
        zero force in a loaded suite run), and a driver that did get it takes the same time
        again as no news (capsule_coil.node ignores a /clock that does not advance)."""
        self.port.clock(t1)
        self.counts["clock"] += 1
        horizon = self.config["coil.watchdog_timeout"] or 0.5
        now = time.monotonic()
        deadline, resend = now + horizon, now + CLOCK_RESEND
        chunk = ChunkPieces(self.runner.t, t1, 1e-9 * self.config.chunk)
        phase = self.runner.state.phase
        with self.wake:
            while True:
                take_pieces(self._pieces, chunk, phase)
                now = time.monotonic()
                if chunk.complete or self.stop_requested.is_set() or now > deadline:
                    break
                if now >= resend:
                    self.port.clock(t1)
                    self.counts["clock"] += 1
                    resend = now + CLOCK_RESEND
                self.wake.wait(0.005)
        out, zero_force = chunk_pieces(chunk, self.runner.driver.limits.frequency_min, phase)
        if chunk.pieces:
            self.applied_until = chunk.reached
        if zero_force:
            self.counts["zero_force"] += 1
            if self.zero_force_from is None:
                self.zero_force_from = self.runner.t
            if not self._starved:
                why = "before a stop" if self.stop_requested.is_set() and time.monotonic() <= deadline \
                    else f"within {horizon:g} s (the driver's watchdog horizon)"
                self.log(f"coil external: no /coil/applied up to t = {t1:.6f} s {why}: integrating with "
                         "zero force until pieces come back")
            self._starved = True
        elif self._starved and chunk.complete:
            self.log(f"coil external: pieces from the driver again at t = {t1:.6f} s")
            self._starved = False
        return out

    def _compute(self, limit: float = 0.0, wait: bool = True) -> Chunk:
        if wait:
            self._wait_for_clients()
        self.port.apply_pending(self.runner.driver)
        duration = self.config["duration"]
        if duration and (not limit or duration < limit):
            limit = duration
        t0 = time.perf_counter()
        if self.external:
            t1 = self.runner.next_boundary(limit)
            chunk = self.runner.step(t1, self._external_pieces(t1) if t1 > self.runner.t else [])
        else:
            chunk = self.runner.step(self.runner.next_boundary(limit))
            if chunk.pieces:
                self.applied_until = chunk.pieces[-1].t1
        self.timing["integrate"] += time.perf_counter() - t0
        return chunk

    def _handle_requests(self) -> None:
        if self.port.conflict():
            self.request_stop(drain=True)
        if self.port.apply_pending(self.runner.driver):
            self._publish_status()
        with self.wake:
            reqs, self._requests = self._requests, []
            self._taken = reqs
        for r in reqs:
            if r.kind == "pause":
                self._play_ahead()
                self.paused = r.args["pause"]
                r.finish(True, f"{'paused' if self.paused else 'running'} at t = {self.runner.t:.6f} s", self.runner.t)
            elif r.kind == "step":
                if not self.paused:
                    r.finish(False, "step needs a paused simulator (call sim/pause true first)", self.runner.t)
                    continue
                target = self.runner.t + r.args["duration"]
                while self.runner.t < target - 1e-12 and not self.stop_requested.is_set() \
                        and not self.at_duration(self.runner.t):
                    self._play(self._compute(limit=target, wait=False), None, paced=False)
                if self.runner.t < target - 1e-12:   # the run's duration or a stop came first
                    why = "the run's duration" if self.at_duration(self.runner.t) else "a stop"
                    r.finish(False, f"stopped at t = {self.runner.t:.6f} s before the step's end "
                                    f"{target:.6f} s ({why})", self.runner.t)
                else:
                    r.finish(True, f"stepped to t = {self.runner.t:.6f} s", self.runner.t)
            elif r.kind == "reset":
                self._reset(r)
        with self.wake:
            self._taken = []
        if self.runner.t >= self._next_status:
            self._publish_status()

    def _reset(self, r: SimRequest) -> None:
        if self.external:
            r.finish(False, "coil.driver external: the driver node's clock cannot go back to 0; "
                            "restart the driver node and the simulator instead", self.runner.t)
            return
        self._ahead = None  # integrated but never published: dropping it leaves no trace
        a = r.args
        model = None
        if a["fold"]:
            try:
                model = build_config({**{k: v for k, v in self.config.values.items() if PARAMETERS[k].default != v},
                                      "fold": a["fold"], "folds": []}).model
            except ValueError as exc:    # ParameterError
                r.finish(False, str(exc), self.runner.t)
                return
        try:
            if a["use_state"]:
                self.runner.reset(a["x_c"], a["v_c"], a["x_r"], a["v_r"], model=model)
            else:
                self.runner.reset(0.0, 0.0, 0.0, 0.0, model=model)
        except ValueError as exc:
            r.finish(False, str(exc), self.runner.t)
            return
        self.pacer.restart()
        self._next_status = 0.0
        self.port.cancel_pending("simulator reset: driver replaced", self.runner.driver)
        r.finish(True, f"reset to t = 0 (fold: {a['fold'] or 'unchanged'})", 0.0)

    def _publish_status(self) -> None:
        self.port.status(self.runner.driver, self.runner.t)
        self._next_status = self.runner.t + 1.0 / self.config["status_rate"] - 1e-12

    def _play(self, chunk: Chunk, midway: Callable[[], None] | None, paced: bool | None = None) -> None:
        """Publish the chunk's messages in model-time order; call `midway` halfway through
        (the next chunk is integrated there, away from the batch at the chunk's end).
        Lossless topics nobody subscribes to are not built (no one could receive them)."""
        seg = chunk.seg
        c = self.config
        paced = (not self.fast) if paced is None else paced
        seq = seg.seq
        se, ce = c.state_every, c.clock_every
        want_state = bool(se) and self.port.wants_state()
        none = np.zeros(len(seq), dtype=bool)
        m_state = (seq % se == 0) if want_state else none
        # external coil: /clock goes out at each chunk's end before the chunk (_external_pieces)
        m_clock = (seq % ce == 0) if not self.external else none
        idx_a = np.flatnonzero(m_state | m_clock)   # samples that publish something, in order
        is_state = m_state[idx_a].tolist()
        is_clock = m_clock[idx_a].tolist()
        times = seg.t[idx_a].tolist()
        seqs = seq[idx_a].tolist()
        if want_state:
            self.port.start_chunk(chunk, idx_a)
        mid = len(times) // 2
        for n in range(len(times)):
            t = times[n]
            if paced:
                self._pace(t)
            if is_state[n]:
                self.port.state(n, seqs[n] // se)
                self.counts["state"] += 1
            if is_clock[n]:
                self.port.clock(t)
                self.counts["clock"] += 1
            if midway is not None and n == mid:
                midway()
                midway = None
        if paced:
            self._pace(chunk.t1)
        if midway is not None:
            midway()
        batches, events = self.port.end_chunk(chunk)
        self.counts["batch"] += batches
        self.counts["events"] += events
        if chunk.t1 >= self._next_status:
            self.port.status(self.runner.driver, chunk.t1)
            self._next_status = chunk.t1 + 1.0 / c["status_rate"] - 1e-12

    def _pace(self, t: float) -> None:
        if self.pacer.pace(t):
            self.counts["late"] += 1

    def _summary(self) -> None:
        c = self.counts
        self.log(f"stopped at t = {self.runner.t:.6f} s model time: {c['state']} state, {c['batch']} batches, "
                 f"{c['events']} events, {c['clock']} clock; real-time schedule restarted {c['late']} time(s); "
                 f"publish blocked {c['blocked']} time(s), longest stall {self.max_stall:.3f} s, dropped {c['dropped']} "
                 f"(only on a forced stop or a subscriber given up)"
                 + (f"; coil external: {c['zero_force']} chunk(s) at zero force (no pieces in time)"
                    if self.external else ""))
        lateness = self.pacer.summary()
        if lateness:
            self.log(f"real-time schedule: {lateness}")
        wall = time.perf_counter() - self.t_start
        self.log(f"since start-up {wall:.3f} s wall: " + ", ".join(f"{k} {v:.3f} s" for k, v in self.timing.items()))
        # the same account as one machine-readable line (a supervisor reads this, not the log text)
        summary("capsule_sim", model_time=self.runner.t, exit_code=self.exit_code, external_coil=self.external,
                zero_force_chunks=c["zero_force"], zero_force_from=self.zero_force_from,
                applied_until=self.applied_until, state=c["state"], batches=c["batch"], events=c["events"],
                clock=c["clock"], late=c["late"], blocked=c["blocked"], dropped=c["dropped"],
                longest_stall=round(self.max_stall, 6), wall=round(wall, 3), **self.port.account())

    max_stall = 0.0   # longest wall time one publish stayed blocked [s] (the port sets it)
