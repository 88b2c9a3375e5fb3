"""capsule_bag without ROS processes: file layout, loss check, splitting, loader, damaged files,
analysis. Bags are written by BagWriter from CDR bytes serialized by rosbags, read back by
rosbags, the mcap library and capsule_bag.load."""
from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from capsule_bag import BagError, BagWarning, load, msgdefs, synthetic
from capsule_analysis.analyze import summarize
from capsule_bag.info import bag_info
from capsule_bag.loader import typestore_for
from capsule_bag.reader import BagReader
from capsule_bag.recover import recover
from capsule_bag.seqcheck import SeqChecker, layout_for, read_leading
from capsule_bag.writer import BagWriter

REPO = Path(__file__).resolve().parent.parent
CLI = [sys.executable, str(REPO / "tools" / "capsule_cli.py")]
SEP = "=" * 80


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True, timeout=120)


def _state_msgs(n: int, start_seq: int = 0, frame: str = "intestine"):
    ts = typestore_for({"capsule_msgs/msg/CapsuleState":
                        msgdefs.full_text("capsule_msgs/msg/CapsuleState")})
    T = ts.types
    for i in range(start_seq, start_seq + n):
        m = T["capsule_msgs/msg/CapsuleState"](
            header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
                sec=i // 1000, nanosec=(i % 1000) * 1_000_000), frame_id=frame),
            seq=i, x_m=i * 1.0, v_m=0.0, x_c=i * 1e-3, v_c=1e-3, x_r=0.0, v_r=0.0, f_e=0.0,
            f_i=0.0, f_b=0.0, f_f=0.0, amplitude=0.5, frequency=20.0, phase=0.0, mode=i % 18,
            fold_contact=bool(i % 2))
        yield i, bytes(ts.serialize_cdr(m, "capsule_msgs/msg/CapsuleState"))


def _installed_msg(pkg: str, typ: str) -> str:
    for prefix in msgdefs.search_prefixes():
        f = prefix / "share" / pkg / "msg" / f"{typ}.msg"
        if f.is_file():
            return f.read_text()
    return (REPO / pkg / "msg" / f"{typ}.msg").read_text()


# -- file layout ---------------------------------------------------------------------------

def test_schema_is_msg_text_then_each_dependency_once_after_80_equals():
    text = msgdefs.full_text("capsule_msgs/msg/CapsuleState")
    expected = (_installed_msg("capsule_msgs", "CapsuleState")
                + f"\n{SEP}\nMSG: std_msgs/Header\n" + _installed_msg("std_msgs", "Header")
                + f"\n{SEP}\nMSG: builtin_interfaces/Time\n"
                + _installed_msg("builtin_interfaces", "Time"))
    assert text == expected


def test_nested_dependencies_are_depth_first_and_deduplicated():
    text = msgdefs.full_text("capsule_msgs/msg/HybridEventArray")
    heads = [line for line in text.splitlines() if line.startswith("MSG: ")]
    # Root deps sorted: capsule_msgs/HybridEvent, std_msgs/Header; Header is first met inside
    # HybridEvent (with its Time), so it is not repeated at the root.
    assert heads == ["MSG: capsule_msgs/HybridEvent", "MSG: std_msgs/Header",
                     "MSG: builtin_interfaces/Time"]
    assert text.count(SEP) == 3


def test_file_carries_rosbag2_profile_channel_metadata_and_records(tmp_path):
    w = BagWriter(tmp_path / "b", run_metadata={"capsule_run": {"command_line": "x y"}})
    qos = [{"history": "unknown", "depth": 0, "reliability": "reliable",
            "durability": "volatile", "deadline": {"sec": 9223372036, "nsec": 854775807},
            "lifespan": {"sec": 9223372036, "nsec": 854775807}, "liveliness": "automatic",
            "liveliness_lease_duration": {"sec": 9223372036, "nsec": 854775807},
            "avoid_ros_namespace_conventions": False}]
    w.add_topic("/capsule/state", "capsule_msgs/msg/CapsuleState", qos, "RIHS01_abc")
    for i, data in _state_msgs(10):
        w.write("/capsule/state", 1000 + i, data)
    w.close()
    f = tmp_path / "b" / "b_0.mcap"
    with open(f, "rb") as fh:
        r = make_reader(fh)
        header, summary = r.get_header(), r.get_summary()
        meta = {m.name: m.metadata for m in r.iter_metadata()}
    assert header.profile == "ros2"
    (schema,) = summary.schemas.values()
    assert (schema.name, schema.encoding) == ("capsule_msgs/msg/CapsuleState", "ros2msg")
    assert schema.data.decode() == msgdefs.full_text("capsule_msgs/msg/CapsuleState")
    (ch,) = summary.channels.values()
    assert ch.message_encoding == "cdr"
    assert yaml.safe_load(ch.metadata["offered_qos_profiles"]) == qos
    assert ch.metadata["topic_type_hash"] == "RIHS01_abc"
    assert all(c.compression == "zstd" for c in summary.chunk_indexes)
    bag = yaml.safe_load(meta["rosbag2"]["serialized_metadata"])
    assert bag["version"] == 9 and bag["storage_identifier"] == "mcap"
    assert bag["message_count"] == 10
    assert bag["topics_with_message_count"][0]["topic_metadata"]["offered_qos_profiles"] == qos
    assert meta["capsule_run"]["command_line"] == "x y"
    assert json.loads(meta["capsule_sequence"]["/capsule/state"])["last"] == {"seq": 9}
    dir_meta = yaml.safe_load((tmp_path / "b" / "metadata.yaml").read_text())
    assert dir_meta["rosbag2_bagfile_information"]["relative_file_paths"] == ["b_0.mcap"]


# -- loss check ----------------------------------------------------------------------------

@pytest.mark.parametrize("frame", ["", "a", "abc", "intestine", "x" * 13])
def test_sequence_fields_are_read_from_cdr_at_any_header_alignment(frame):
    ts = typestore_for({"capsule_msgs/msg/CapsuleStateBatch":
                        msgdefs.full_text("capsule_msgs/msg/CapsuleStateBatch")})
    s = synthetic.samples(np.arange(7, 12))
    m = ts.types["capsule_msgs/msg/CapsuleStateBatch"](
        header=ts.types["std_msgs/msg/Header"](
            stamp=ts.types["builtin_interfaces/msg/Time"](sec=1, nanosec=2), frame_id=frame),
        batch_seq=123456789012, first_seq=7, dt=1e-4,
        **{k: s[k] for k in ("t", *synthetic.FIELDS, "mode", "fold_contact")})
    data = bytes(ts.serialize_cdr(m, "capsule_msgs/msg/CapsuleStateBatch"))
    lay = layout_for("capsule_msgs/msg/CapsuleStateBatch",
                     msgdefs.full_text("capsule_msgs/msg/CapsuleStateBatch"))
    assert read_leading(lay, data) == {"batch_seq": 123456789012, "first_seq": 7, "n": 5}


def test_gaps_and_restarts_are_told_apart():
    text = msgdefs.full_text("capsule_msgs/msg/CapsuleState")
    c = SeqChecker()
    c.add_topic("/s", "capsule_msgs/msg/CapsuleState", text)
    for seq in [0, 1, 2, 4, 5, 0, 1]:                  # 3 lost; then a simulator reset
        _, data = next(_state_msgs(1, seq))
        c.add("/s", data)
    s = c.summary()["/s"]
    assert s["gaps"] == [["seq", 2, 4]]
    assert s["restarts"] == 1 and s["count"] == 7


def test_batches_must_tile_the_sample_sequence(tmp_path):
    w = BagWriter(tmp_path / "b")
    w.add_topic("/capsule/state_batch", "capsule_msgs/msg/CapsuleStateBatch")
    msgs = [m for m in synthetic.cdr_messages(0.05, topics=("/capsule/state_batch",))]
    for k, (topic, _t, log, data) in enumerate(msgs):
        if k != 2:                                     # drop batch 2 = samples 200..299
            w.write(topic, log, data)
    w.close()
    gaps = bag_info(tmp_path / "b").gaps["/capsule/state_batch"]
    assert ["batch_seq", 1, 3] in gaps and ["first_seq", 199, 300] in gaps


# -- splitting -----------------------------------------------------------------------------

def test_split_by_size_keeps_every_message_in_order(tmp_path):
    w = BagWriter(tmp_path / "b", max_size=64 * 1024, chunk_size=16 * 1024)
    w.add_topic("/capsule/state", "capsule_msgs/msg/CapsuleState")
    for i, data in _state_msgs(3000):
        w.write("/capsule/state", 1_000_000 * i, data)
    w.close()
    files = sorted((tmp_path / "b").glob("*.mcap"))
    raw = sum(len(d) for _, d in _state_msgs(3000))
    assert 3 <= len(files) <= raw // (64 * 1024) + 1      # split, but not on every message
    for f in files:
        assert f.stat().st_size < 64 * 1024 + 20 * 1024   # one chunk + summary over at most
    run = load(tmp_path / "b")
    assert run.complete
    np.testing.assert_array_equal(run["/capsule/state"]["seq"], np.arange(3000))
    meta = yaml.safe_load((tmp_path / "b" / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    assert [Path(p).name for p in info["relative_file_paths"]] == \
        [f"b_{k}.mcap" for k in range(len(files))]
    assert sum(f["message_count"] for f in info["files"]) == info["message_count"] == 3000
    with AnyReader([tmp_path / "b"], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        seqs = [r.deserialize(raw, c.msgtype).seq for c, _t, raw in r.messages()]
    assert seqs == list(range(3000))


def test_split_by_duration_starts_a_file_per_interval(tmp_path):
    w = BagWriter(tmp_path / "b", max_duration_ns=1_000_000_000)
    w.add_topic("/capsule/state", "capsule_msgs/msg/CapsuleState")
    for i, data in _state_msgs(350):
        w.write("/capsule/state", 10_000_000 * i, data)       # 100 Hz for 3.5 s
    w.close()
    counts = [f["message_count"] for f in yaml.safe_load(
        (tmp_path / "b" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["files"]]
    assert counts == [100, 100, 100, 50]


# -- loader --------------------------------------------------------------------------------

def test_loader_gives_per_sample_columns_equal_to_what_was_published(tmp_path):
    synthetic.write_bag(tmp_path / "b", 0.35)
    run = load(tmp_path / "b")
    b = run["/capsule/state_batch"]
    assert b.batched and b.count == 35
    n = 3500
    expect = synthetic.samples(np.arange(n))
    np.testing.assert_array_equal(b["seq"], np.arange(n))
    for k in ("t", *synthetic.FIELDS, "mode", "fold_contact"):
        np.testing.assert_array_equal(b[k], expect[k], err_msg=k)
    np.testing.assert_array_equal(b.messages["batch_seq"], np.arange(35))
    s = run["/capsule/state"]
    np.testing.assert_array_equal(s["seq"], np.arange(350))
    np.testing.assert_array_equal(s["x_c"], expect["x_c"][::10])
    np.testing.assert_allclose(s["stamp"], expect["t"][::10], atol=1e-9)
    assert "MODE_NCK_VC0_NCB" not in s                      # constants are not columns
    st = run["/controller/status"]
    assert list(st["phase_label"]) == ["cruise", "cruise", "cruise", "cruise"]


def test_loader_does_not_import_rclpy(tmp_path):
    synthetic.write_bag(tmp_path / "b", 0.05)
    code = ("import sys, capsule_bag; r = capsule_bag.load(sys.argv[1]); "
            "assert 'rclpy' not in sys.modules and 'capsule_sim' not in sys.modules and 'capsule_model' not in sys.modules; "
            "print(len(r['/capsule/state']['x_c']))")
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "b")],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "50"


# -- damaged files -------------------------------------------------------------------------

def _chunked_bag(tmp_path, n=400, per_chunk=20) -> Path:
    """A single-file bag whose chunks hold exactly `per_chunk` messages each."""
    w = BagWriter(tmp_path / "b", flush_interval=0.0)
    w.add_topic("/capsule/state", "capsule_msgs/msg/CapsuleState")
    for i, data in _state_msgs(n):
        w.write("/capsule/state", 1_000_000 * i, data)
        if (i + 1) % per_chunk == 0:
            w.tick()
    w.close()
    return tmp_path / "b" / "b_0.mcap"


def _complete_chunks_before(path: Path, cut: int) -> int:
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    return sum(1 for c in chunks if c.chunk_start_offset + c.chunk_length <= cut)


@pytest.mark.parametrize("fraction", [0.1, 0.5, 0.8, 0.995])   # 0.995: inside the summary
def test_truncated_file_loads_up_to_the_last_complete_chunk(tmp_path, fraction):
    full = _chunked_bag(tmp_path)
    data = full.read_bytes()
    cut = int(len(data) * fraction)
    bad = tmp_path / "cut.mcap"
    bad.write_bytes(data[:cut])
    expected = 20 * _complete_chunks_before(full, cut)
    assert 0 < expected <= 400
    with pytest.warns(BagWarning, match="truncated"):
        run = load(bad)
    np.testing.assert_array_equal(run["/capsule/state"]["seq"], np.arange(expected))
    with pytest.raises(BagError, match="cut.mcap"):
        load(bad, strict=True)

    r = cli("info", bad)
    assert r.returncode == 1
    assert f"{bad}" in r.stderr and "truncated" in r.stderr
    assert f"Count: {expected} |" in r.stdout

    out, (report,) = recover(bad)
    assert report["messages"] == expected and not report["source_complete"]
    assert BagReader(out).read_all().complete
    with AnyReader([out], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as ar:
        seqs = [ar.deserialize(raw, c.msgtype).seq for c, _t, raw in ar.messages()]
    assert seqs == list(range(expected))
    assert cli("info", out).returncode == 0


def test_recover_cli_writes_a_clean_copy_of_a_bag_directory(tmp_path):
    full = _chunked_bag(tmp_path)
    data = full.read_bytes()
    expected = 20 * _complete_chunks_before(full, len(data) // 2)
    full.write_bytes(data[: len(data) // 2])              # as a SIGKILL would leave it
    (tmp_path / "b" / "metadata.yaml").unlink()
    r = cli("bag", "recover", tmp_path / "b")
    assert r.returncode == 0, r.stderr
    assert "was damaged" in r.stdout and "truncated" in r.stdout
    fixed = tmp_path / "b.recovered"
    assert (fixed / "metadata.yaml").is_file()
    with AnyReader([fixed], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as ar:
        n = sum(1 for _ in ar.messages())
    assert n == expected > 0


@pytest.mark.parametrize("content,why", [(b"", "empty file"),
                                         (b"hello, this is not a bag\n" * 10, "not an MCAP"),
                                         (b"\x89PNG\r\n\x1a\n" + bytes(100), "not an MCAP")])
def test_non_mcap_file_is_refused_by_every_command_naming_the_file(tmp_path, content, why):
    bad = tmp_path / "notabag.mcap"
    bad.write_bytes(content)
    with pytest.raises(BagError, match=why):
        load(bad)
    for cmd in (["info"], ["bag", "recover"], ["analyze"]):
        r = cli(*cmd, bad)
        assert r.returncode == 2, (cmd, r.stdout, r.stderr)
        assert str(bad) in r.stderr and why in r.stderr
        assert "Traceback" not in r.stderr


def test_missing_file_is_reported_not_raised(tmp_path):
    r = cli("info", tmp_path / "nope.mcap")
    assert r.returncode == 2 and "nope.mcap: no such file" in r.stderr
    with pytest.raises(BagError, match="no such file"):
        load(tmp_path / "nope.mcap")


def test_mcap_library_decodes_every_message(tmp_path):
    synthetic.write_bag(tmp_path / "b", 0.1)
    counts: dict[str, int] = {}
    with open(tmp_path / "b" / "b_0.mcap", "rb") as f:
        for _s, ch, _m, dec in make_reader(f, decoder_factories=[DecoderFactory()]) \
                .iter_decoded_messages():
            counts[ch.topic] = counts.get(ch.topic, 0) + 1
            if ch.topic == "/capsule/state":
                assert dec.x_c == pytest.approx(synthetic.samples([dec.seq * 10])["x_c"][0])
    assert counts == {"/capsule/state_batch": 10, "/capsule/state": 100, "/capsule/events": 10,
                      "/controller/status": 1, "/coil/command": 1}


# -- analysis ------------------------------------------------------------------------------

def test_analyze_reports_v_avg_crossing_and_modes_from_the_recording(tmp_path):
    synthetic.write_bag(tmp_path / "b", 1.2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sm = summarize(load(tmp_path / "b"))
    s = synthetic.samples(np.arange(12000))
    assert sm.v_avg == pytest.approx((s["x_c"][-1] - s["x_c"][0]) / (s["t"][-1] - s["t"][0]))
    (ep,) = sm.episodes                                   # fold contact 0.5 .. 0.8 s
    assert ep.left == "forward" and ep.end - ep.begin == pytest.approx(0.3, abs=2e-4)
    (fc,) = sm.crossings        # no recorded simulator, so no fold geometry: the episode alone
    assert fc.contact == [ep] and fc.crossed_at is None and fc.far_end is None
    assert set(sm.phases) == {"cruise", "engaged", "crossing", "crossed"}
    assert sm.phases["engaged"]["time"] == pytest.approx(0.1, abs=1e-9)
    dx = s["x_c"][6000] - s["x_c"][5000]
    assert sm.phases["engaged"]["dx"] == pytest.approx(dx, rel=1e-9)
    assert sum(sm.modes.values()) == pytest.approx(1.0)
    r = cli("analyze", tmp_path / "b", "--out", tmp_path / "fig")
    assert r.returncode == 0, r.stderr
    assert "contact 0.5000..0.8000 s left forward" in r.stdout
    for name in ("xc_excitation.png", "phase_portrait.png", "psd_vc.png"):
        png = (tmp_path / "fig" / name).read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_info_shows_the_model_time_span_and_each_topics_first_message(tmp_path):
    """`info` on a bag whose /capsule/state begins 0.6 s after the rest: the model-time span is
    the stamps' (synthetic stamps = log time - t0: 0 .. last sample), each topic's first
    message with its offset from the bag's start."""
    from capsule_bag.info import bag_info, format_info
    from capsule_bag.writer import BagWriter
    w = BagWriter(tmp_path / "late")
    for t in synthetic.TOPICS:
        w.add_topic(t, synthetic.TYPES[t])
    t0 = 1_000_000_000_000     # cdr_messages' log time of model time 0
    for topic, _typ, log_time, data in synthetic.cdr_messages(1.2):
        if topic == "/capsule/state" and log_time < t0 + 600_000_000:
            continue
        w.write(topic, log_time, data)
    w.close()
    info = bag_info(tmp_path / "late")
    last = synthetic.samples(np.arange(12000))["t"][-1]
    assert info.model_span == (0, int(round(last * 1e9)))
    assert info.times["/capsule/state"].first_log - info.contents.start == 600_000_000
    assert info.times["/capsule/state"].first_stamp == 600_000_000
    text = format_info(info)
    assert f"Model time:        0.000000000 .. {last:.9f} s ({last:.3f} s, header stamps)" in text
    assert "/capsule/state: +0.600 s; stamp 0.600000000 s" in text
    assert "/capsule/state_batch: +0.000 s; stamp 0.000000000 s" in text
