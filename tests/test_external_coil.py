"""What the simulator integrates for a chunk with coil.driver external (capsule_sim.external_coil,
no ROS): the driver's pieces exactly when they came, zero force flagged whenever it was put in,
also when a stop ended the wait (issue 23, case 3). Values checkable by hand: chunk 0.01 s,
A in N, f in Hz, phase by phase' = 2 pi f."""
from __future__ import annotations

import math

import pytest

from capsule_coil.contract import Piece
from capsule_sim.external_coil import ChunkPieces, chunk_pieces, take_pieces

EPS = 1e-11


def test_pieces_covering_the_chunk_are_integrated_as_sent_and_not_flagged():
    queue = [Piece(0.0, 0.005, 0.1, 50.0, 0.1, 50.0, 0.0), Piece(0.005, 0.01, 0.1, 50.0, 0.12, 50.0, 1.5707963)]
    sent = list(queue)
    c = ChunkPieces(0.0, 0.01, EPS)
    take_pieces(queue, c, phase=0.0)
    assert c.complete and queue == []
    assert chunk_pieces(c, 10.0, 0.0) == (sent, False)


def test_pieces_arriving_in_two_messages_join_and_the_rest_stays_queued():
    c = ChunkPieces(0.01, 0.02, EPS)
    queue = [Piece(0.01, 0.015, 0.2, 12.0, 0.2, 12.0, 0.0)]
    take_pieces(queue, c, 0.0)
    assert not c.complete and c.reached == 0.015
    queue += [Piece(0.015, 0.02, 0.2, 12.0, 0.2, 12.0, 0.377), Piece(0.02, 0.03, 0.2, 12.0, 0.2, 12.0, 0.754)]
    take_pieces(queue, c, 0.0)
    assert c.complete and [p.t1 for p in c.pieces] == [0.015, 0.02]
    assert queue == [Piece(0.02, 0.03, 0.2, 12.0, 0.2, 12.0, 0.754)]   # the next chunk's


def test_a_piece_begun_before_the_chunk_is_cut_on_its_line_and_older_ones_dropped():
    # A 0 -> 0.2 N over [0, 0.02]: at 0.01 s A = 0.1 N; f 50 Hz: phase 2 pi 50 0.01 = pi
    queue = [Piece(0.0, 0.005, 0.0, 50.0, 0.0, 50.0, 0.0), Piece(0.0, 0.02, 0.0, 50.0, 0.2, 50.0, 0.0)]
    c = ChunkPieces(0.01, 0.02, EPS)
    take_pieces(queue, c, 0.0)
    (p,) = c.pieces
    assert (p.t0, p.t1) == (0.01, 0.02)
    assert p.amplitude0 == pytest.approx(0.1, abs=1e-15) and p.amplitude1 == 0.2
    assert p.phase0 == pytest.approx(math.pi, abs=1e-12)
    assert chunk_pieces(c, 10.0, 0.0)[1] is False


@pytest.mark.parametrize("why", ["the driver's horizon passed", "a stop came while waiting"])
def test_a_chunk_without_any_piece_is_zero_force_and_flagged(why):
    """Both ways a wait ends without pieces give the same answer: the whole chunk at A = 0 from
    the model's phase, flagged so that the node counts it (before issue 23 a stop gave [],
    integrated at zero force and not counted)."""
    c = ChunkPieces(2.84, 2.85, EPS)
    take_pieces([], c, phase=4.0)
    pieces, zero = chunk_pieces(c, frequency=10.0, phase=4.0)
    assert zero is True
    assert pieces == [Piece(2.84, 2.85, 0.0, 10.0, 0.0, 10.0, 4.0)]


def test_a_gap_before_the_drivers_first_piece_is_zero_force_and_flagged():
    c = ChunkPieces(0.0, 0.01, EPS)
    take_pieces([Piece(0.004, 0.01, 0.1, 50.0, 0.1, 50.0, 0.0)], c, phase=0.0)
    pieces, zero = chunk_pieces(c, 10.0, 0.0)
    assert zero is True and c.complete
    assert pieces[0] == Piece(0.0, 0.004, 0.0, 50.0, 0.0, 50.0, 0.0) and pieces[1].t0 == 0.004


def test_pieces_short_of_the_chunks_end_are_integrated_to_where_they_end_nothing_invented():
    c = ChunkPieces(0.0, 0.01, EPS)
    take_pieces([Piece(0.0, 0.006, 0.1, 50.0, 0.1, 50.0, 0.0)], c, 0.0)
    pieces, zero = chunk_pieces(c, 10.0, 0.0)
    assert not zero and not c.complete and pieces[-1].t1 == 0.006


def test_the_driver_applying_zero_is_not_counted_as_zero_force_put_in():
    """A = 0 applied by the driver (idle, deactivated) is the driver's force, not the simulator's."""
    c = ChunkPieces(0.0, 0.01, EPS)
    take_pieces([Piece(0.0, 0.01, 0.0, 10.0, 0.0, 10.0, 0.0)], c, 0.0)
    assert chunk_pieces(c, 10.0, 0.0)[1] is False
