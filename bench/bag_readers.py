"""capsule_bag's own MCAP record scan and CDR `seq` reader against the libraries, no ROS:
(1) reading speed of every message of a bag: capsule_bag.reader.BagReader vs mcap's
make_reader().iter_messages() (seeking, and non-seeking on a pipe-like stream), and full decoding
(mcap_ros2 / rosbags) for scale; (2) the `seq` counters: seqcheck.read_leading vs rosbags'
deserialize_cdr(...).seq, msgs/s; (3) damaged copies of the same file (truncated at 10/50/80/99.5 %,
bad magic, one corrupted chunk): how many messages each reader delivers before it stops, against
the count held by the complete chunks (a chunk's messages are lost as a whole).

    ./capsule demo --fold case3 --fast --duration 3 -o /tmp/x
    .venv/bin/python bench/bag_readers.py /tmp/x/x_0.mcap
"""
from __future__ import annotations

import argparse
import io
import sys
import tempfile
import time
import warnings
from pathlib import Path


def best(fn, reps: int = 3) -> tuple[float, object]:
    out = None
    t = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        out = fn()
        t = min(t, time.perf_counter() - t0)
    return t, out


def ours(path: Path) -> tuple[int, list[str]]:
    from capsule_bag.reader import BagError, BagReader
    try:
        r = BagReader(path)
        n = sum(1 for _ in r.messages())
        return n, r.contents.problems
    except BagError as e:
        return 0, [f"BagError: {e}"]


class _NoSeek(io.RawIOBase):
    """A file that cannot seek (as a pipe): make_reader picks the NonSeekingReader."""

    def __init__(self, f):
        self._f = f

    def readable(self):
        return True

    def readinto(self, b):
        data = self._f.read(len(b))
        b[:len(data)] = data
        return len(data)


def lib(path: Path, seeking: bool = True) -> tuple[int, list[str]]:
    from mcap.reader import make_reader
    n = 0
    try:
        with open(path, "rb") as f:
            src = f if seeking else io.BufferedReader(_NoSeek(f))
            for _ in make_reader(src).iter_messages(log_time_order=False):
                n += 1
    except Exception as e:      # noqa: BLE001 - what the library raises is what we measure
        return n, [f"{type(e).__name__}: {str(e)[:90]}"]
    return n, []


def decode_all(path: Path) -> int:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    with open(path, "rb") as f:
        return sum(1 for _ in make_reader(f, decoder_factories=[DecoderFactory()])
                   .iter_decoded_messages(log_time_order=False))


def seq_bench(path: Path) -> None:
    from capsule_bag.loader import typestore_for
    from capsule_bag.reader import BagReader
    from capsule_bag.seqcheck import layout_for, read_leading
    r = BagReader(path)
    msgs = list(r.messages())
    c = r.contents
    ts = typestore_for(c.schemas)
    print("\n(2) seq counters, per topic (msgs/s, best of 3):")
    print(f"  {'topic':28s} {'n':>6s} {'read_leading':>13s} {'rosbags full':>13s} {'ratio':>6s}"
          " agree")
    for topic, meta in sorted(c.topics.items()):
        typ = meta["type"]
        lay = layout_for(typ, c.schemas[typ])
        if not lay.useful:
            continue
        datas = [m.data for m in msgs if m.topic == topic]
        if not datas:
            continue
        ta, va = best(lambda lay=lay, datas=datas: [read_leading(lay, d) for d in datas])
        tb, vb = best(lambda typ=typ, datas=datas: [ts.deserialize_cdr(d, typ) for d in datas])
        agree = all(getattr(b, k) == v for a, b in zip(va, vb) for k, v in a.items() if k != "n")
        print(f"  {topic:28s} {len(datas):6d} {len(datas) / ta:13.0f} {len(datas) / tb:13.0f} "
              f"{tb / ta:6.1f} {agree}")


def damaged(path: Path, tmp: Path) -> None:
    from mcap.data_stream import ReadDataStream
    from mcap.reader import make_reader
    from mcap.records import Chunk, Message
    from mcap.stream_reader import breakup_chunk
    data = path.read_bytes()
    with open(path, "rb") as f:
        rd = make_reader(f)
        chunks = rd.get_summary().chunk_indexes
        stats = rd.get_summary().statistics
    total = stats.message_count

    counts = {}
    with open(path, "rb") as f:         # messages per chunk, from the intact file
        for c in chunks:
            f.seek(c.chunk_start_offset + 9)
            ch = Chunk.read(ReadDataStream(io.BytesIO(f.read(c.chunk_length - 9))))
            counts[c.chunk_start_offset] = sum(isinstance(r, Message) for r in breakup_chunk(ch))

    def c_count(c):
        return counts[c.chunk_start_offset]

    cases = []
    for frac in (0.1, 0.5, 0.8, 0.995):
        cut = int(len(data) * frac)
        exp = sum(c_count(c) for c in chunks if c.chunk_start_offset + c.chunk_length <= cut)
        cases.append((f"truncated {frac * 100:g}%", data[:cut], exp))
    cases.append(("bad magic", b"\x89PNG\r\n\x1a\n" + data[8:], 0))
    mid = chunks[len(chunks) // 2]
    bad = bytearray(data)
    at = mid.chunk_start_offset + mid.chunk_length // 2
    bad[at:at + 16] = bytes(b ^ 0xFF for b in bad[at:at + 16])
    cases.append((f"chunk {len(chunks) // 2}/{len(chunks)} corrupted", bytes(bad),
                  total - c_count(mid)))
    print(f"\n(3) damaged copies ({len(chunks)} chunks, {total} messages); messages delivered "
          "(expected = those in intact complete chunks):")
    print(f"  {'case':26s} {'expect':>6s} {'ours':>6s} {'mcap seek':>9s} {'mcap noseek':>11s}")
    notes = []
    for name, blob, exp in cases:
        p = tmp / "d.mcap"
        p.write_bytes(blob)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            (a, pa), (b, pb), (c, pc) = ours(p), lib(p, True), lib(p, False)
        print(f"  {name:26s} {exp:6d} {a:6d} {b:9d} {c:11d}")
        for who, pr in (("ours", pa), ("mcap seek", pb), ("mcap noseek", pc)):
            if pr:
                notes.append(f"    {name} / {who}: {pr[0][:140]}")
    print("  what each said:")
    print("\n".join(notes))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("bag", type=Path, help="an .mcap file (e.g. from ./capsule demo)")
    a = ap.parse_args()
    if not a.bag.is_file():
        print(f"{a.bag}: not a file", file=sys.stderr)
        return 2
    print(f"{a.bag}: {a.bag.stat().st_size / 1e6:.1f} MB")
    print("(1) reading every message (s, best of 3):")
    t1, (n1, _) = best(lambda: ours(a.bag))
    t2, (n2, _) = best(lambda: lib(a.bag, True))
    t3, (n3, _) = best(lambda: lib(a.bag, False))
    t4, n4 = best(lambda: decode_all(a.bag), 1)
    print(f"  capsule_bag BagReader        {t1:7.3f} s  {n1} msgs  {n1 / t1:9.0f} msgs/s  x1.00")
    print(f"  mcap make_reader (seeking)   {t2:7.3f} s  {n2} msgs  {n2 / t2:9.0f} msgs/s  "
          f"x{t2 / t1:.2f}")
    print(f"  mcap make_reader (no seek)   {t3:7.3f} s  {n3} msgs  {n3 / t3:9.0f} msgs/s  "
          f"x{t3 / t1:.2f}")
    print(f"  mcap + mcap_ros2 decode      {t4:7.3f} s  {n4} msgs  {n4 / t4:9.0f} msgs/s  "
          f"x{t4 / t1:.2f}")
    seq_bench(a.bag)
    with tempfile.TemporaryDirectory() as d:
        damaged(a.bag, Path(d))
    return 0


if __name__ == "__main__":
    sys.exit(main())
