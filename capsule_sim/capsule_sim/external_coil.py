"""coil.driver external without ROS: which pieces the simulator integrates for one chunk, from
the pieces a driver node published on /coil/applied, and whether any of that chunk's force
was not the driver's (zero force put in where no piece came).

The simulator node waits for pieces (its /coil/applied callback fills the queue) and calls
`take_pieces` at each wake-up; once the wait is over (pieces up to the chunk's end, the
driver's watchdog horizon of wall time passed, or a stop) it calls `chunk_pieces`, whose
answer is what it integrates. Nothing is invented silently: every chunk with zero force put
in is flagged, so the node counts it, whether the wait ended by the horizon or by a stop
(issue 23, case 3: a stop that came while the simulator waited gave an empty list, which the
runner integrated at zero force, uncounted).
"""
from __future__ import annotations

from dataclasses import dataclass, field

from capsule_coil.contract import Piece, piece_from


@dataclass
class ChunkPieces:
    """The pieces gathered so far for the chunk [t0, t1]; `reached` is where they end."""

    t0: float
    t1: float
    eps: float
    reached: float = 0.0
    pieces: list[Piece] = field(default_factory=list)
    filled: bool = False   # a zero-force piece was put in (a gap before the driver's first piece)

    def __post_init__(self) -> None:
        self.reached = self.t0

    @property
    def complete(self) -> bool:
        return self.reached >= self.t1 - self.eps


def take_pieces(queue: list[Piece], chunk: ChunkPieces, phase: float) -> None:
    """Move from `queue` (in the driver's order) into `chunk` what covers it from `chunk.reached`
    on, up to its end. Pieces that end before `reached` are dropped (already integrated); one that
    began before it is cut there (`piece_from`); a gap before a piece (the driver's time starts
    later) is zero force at `phase` (the phase the model stands at) and flags the chunk."""
    t = chunk.reached
    while queue and t < chunk.t1 - chunk.eps:
        p = queue.pop(0)
        if p.t1 <= t + chunk.eps:
            continue
        if p.t0 > t + chunk.eps:
            chunk.pieces.append(Piece(t, p.t0, 0.0, p.frequency0, 0.0, p.frequency0, phase))
            chunk.filled = True
        elif p.t0 < t - chunk.eps:
            p = piece_from(p, t)
        chunk.pieces.append(p)
        t = p.t1
    chunk.reached = t


def chunk_pieces(chunk: ChunkPieces, frequency: float, phase: float) -> tuple[list[Piece], bool]:
    """What to integrate once the wait for `chunk` is over, and whether it holds zero force that
    was not the driver's. Some pieces: exactly those (the runner ends the chunk where they end;
    nothing invented). None at all (horizon passed or a stop came first): the whole chunk at
    zero force (`frequency`, `phase`), flagged, since model time must move on for the run to
    go on and for its end to be a whole chunk."""
    if chunk.pieces:
        return list(chunk.pieces), chunk.filled
    return [Piece(chunk.t0, chunk.t1, 0.0, frequency, 0.0, frequency, phase)], True
