"""Recording and recovering onto a full disk (issue 12): a 2 MiB tmpfs filled up to a given
free space. The writer stops with one line naming the file, keeps every complete chunk (the
file is finished in place: an independent reader, the mcap library, reads it), leaves no
0-byte file; `bag recover` into a full disk says so and leaves nothing behind."""
from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest
from mcap.reader import make_reader

from capsule_bag import synthetic
from capsule_bag.info import bag_info
from capsule_bag.writer import BagWriter, WriteFailed

pytestmark = pytest.mark.timeout(120)

CLI = "tools/capsule_cli.py"


@pytest.fixture
def small_disk(tmp_path):
    """A 2 MiB tmpfs at tmp_path/disk (unmounted afterwards)."""
    d = tmp_path / "disk"
    d.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(d)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root): {r.stderr.strip()}")
    try:
        yield d
    finally:
        subprocess.run(["umount", str(d)], check=True)


def fill(d: Path, free: int) -> None:
    """Leave `free` bytes available on d's file system."""
    st = os.statvfs(d)
    (d / "filler").write_bytes(b"\0" * max(0, st.f_bavail * st.f_frsize - free))
    st = os.statvfs(d)
    assert st.f_bavail * st.f_frsize == free


def mcap_messages(f: Path) -> list[tuple[str, int]]:
    with open(f, "rb") as fh:
        return [(c.topic, m.log_time) for _s, c, m in make_reader(fh).iter_messages(
            log_time_order=False)]


def empty_files(d: Path) -> list[Path]:
    return [p for p in d.rglob("*") if p.is_file() and p.stat().st_size == 0]


def test_writer_on_full_disk_keeps_a_prefix_of_complete_chunks_and_says_so(small_disk):
    fill(small_disk, 600 * 1024)
    sent = []
    w = BagWriter(small_disk / "bag", chunk_size=64 << 10)
    for t in synthetic.TOPICS:
        w.add_topic(t, synthetic.TYPES[t])
    with pytest.raises(WriteFailed) as e:
        for topic, _typ, log_time, data in synthetic.cdr_messages(30.0):
            sent.append((topic, log_time))
            w.write(topic, log_time, data)
    msg = str(e.value)
    assert "\n" not in msg and str(small_disk / "bag" / "bag_0.mcap") in msg
    assert "No space left on device" in msg
    got = mcap_messages(small_disk / "bag" / "bag_0.mcap")   # footer present: a whole file
    assert 0 < len(got) <= len(sent)
    assert got == sent[:len(got)]              # exactly the first messages, in order
    assert f"{len(got)} messages kept" in msg
    info = bag_info(small_disk / "bag")
    assert not info.problems and not info.gaps
    assert empty_files(small_disk) == []
    w.close()                                  # closing again is harmless
    with pytest.raises(ValueError):
        w.write(sent[0][0], 0, b"")


def test_record_onto_full_disk_exits_1_with_one_line_and_a_readable_bag(ros_procs, small_disk):
    fill(small_disk, 600 * 1024)
    bag = small_disk / "run"
    topics = ["/capsule/state", "/capsule/state_batch"]
    rec = ros_procs.start_python([CLI, "record", "-o", str(bag), "--chunk-size", "65536",
                                  "--flush-interval", "0.2", *topics], name="recorder")
    rec.wait_for_line(r"^READY ", timeout=60)
    prod = ros_procs.start_python(["-m", "capsule_bag.synthetic", "--duration", "30",
                                   "--topics", *topics], name="producer")
    assert rec.wait(timeout=60) == 1, rec.output()
    prod.stop()
    out = rec.output()
    assert "Traceback" not in out, out
    errors = [ln for ln in rec.lines if "No space left on device" in ln]
    # the recorder's error, logged under its node name (rclpy: console, /rosout)
    assert len(errors) == 1 and f"[capsule_recorder]: {bag / 'run_0.mcap'}: " in errors[0], out
    got = mcap_messages(bag / "run_0.mcap")
    assert got
    info = bag_info(bag)
    assert not info.problems and not info.gaps, (info.problems, info.gaps)
    n = int(errors[0].split("recording stopped; ")[1].split()[0])
    assert n == len(got)
    assert empty_files(small_disk) == []


def test_record_with_no_space_at_all_leaves_nothing(ros_procs, small_disk):
    fill(small_disk, 0)
    bag = small_disk / "none"
    rec = ros_procs.start_python([CLI, "record", "-o", str(bag), "/capsule/state"],
                                 name="recorder")
    assert rec.wait(timeout=60) == 1, rec.output()
    assert "Traceback" not in rec.output()
    assert len(rec.lines) == 1 and rec.lines[0].startswith(f"record: {bag}"), rec.output()
    assert "No space left on device" in rec.lines[0]
    assert sorted(p.name for p in small_disk.iterdir()) == ["filler"]


def test_bag_recover_into_full_disk_says_so_and_leaves_nothing(ros_procs, tmp_path, small_disk):
    src = tmp_path / "src"
    synthetic.write_bag(src, 0.5, topics=("/capsule/state", "/capsule/state_batch"))
    fill(small_disk, 8 * 1024)
    for target, args in ((small_disk / "out", [str(src), "-o", str(small_disk / "out")]),
                         (small_disk / "one.mcap",
                          [str(src / "src_0.mcap"), "-o", str(small_disk / "one.mcap")])):
        p = ros_procs.start_python([CLI, "bag", "recover", *args], name="recover")
        assert p.wait(timeout=60) == 1, p.output()
        assert "Traceback" not in p.output()
        assert len(p.lines) == 1 and p.lines[0].startswith(f"bag recover: {target}"), p.output()
        assert "No space left on device" in p.lines[0]
        assert sorted(x.name for x in small_disk.iterdir()) == ["filler"]
