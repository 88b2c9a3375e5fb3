"""capsule_view: the run in Foxglove (issue 13).

- Scene functions (pure): the capsule's head at x_c, the magnet at mid-body + x_r, stops red in
  Ck1/Ck2, arrows along the forces' signs, the wall's fold profile = Eq. (1) (the model's
  fold_shape); every scene converts to the SDK's SceneUpdate (no field the schema lacks).
- One real-time demo with `--view` (module fixture): a Foxglove-protocol client (websockets,
  subprotocol foxglove.sdk.v1) connects to the live view while the demo runs, decodes the
  protobuf scenes with the descriptor the server advertised, and a headless Chromium page
  (tests/view_probe.html, raw protocol) connects at the same time and reports what it got. After
  the run: every scene's capsule position equals the bag's x_c at the scene's stamp, and the
  demo's bag is still lossless.
- `./capsule view BAG` on that bag: server info, advertised channels, scenes equal to the bag's
  x_c at their stamps, plots too, the fold drawn from its geometry, seek by playback control.
- Bad input: missing bag, port in use -> one line, exit 2.
"""
from __future__ import annotations

import asyncio
import base64
import contextlib
import json
import shutil
import socket
import struct
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np
import pytest

from rosproc import REPO_ROOT, ProcessTracker

websockets = pytest.importorskip("websockets")
pytest.importorskip("foxglove")
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory  # noqa: E402

from capsule_model.contact import fold_shape  # noqa: E402
from capsule_model.params import FOLD_CASES, CapsuleParams  # noqa: E402
from capsule_view import folds as fm  # noqa: E402
from capsule_view import scene as sc  # noqa: E402
from capsule_view import subprotocol  # noqa: E402

CAPSULE = str(REPO_ROOT / "capsule")
SUBPROTOCOL = "foxglove.sdk.v1"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


# --- a minimal Foxglove WebSocket protocol client ------------------------------------------

def message_class(schema_b64: str, name: str = "foxglove.SceneUpdate"):
    """The protobuf message class `name` from the FileDescriptorSet the server advertised."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


scene_class = message_class


class Collected:
    def __init__(self) -> None:
        self.info: dict | None = None
        self.channels: dict[str, dict] = {}
        self.scenes: list = []          # (log_time, SceneUpdate)
        self.plots: list[dict] = []
        self.intestine: list = []
        self.counts: dict[str, int] = {}
        self.error: str | None = None
        self.seek_ack: int | None = None   # len(scenes) when the server's did_seek state arrived


async def _collect(url: str, out: Collected, *, topics: list[str], until, control=None,
                   timeout: float = 30.0, subprotocol: str = SUBPROTOCOL) -> None:
    async with websockets.connect(url, subprotocols=[subprotocol], max_size=None,
                                  open_timeout=10) as ws:
        assert ws.subprotocol == subprotocol
        deadline = time.monotonic() + timeout
        subscribed: dict[int, str] = {}
        classes: dict[str, object] = {}
        while time.monotonic() < deadline and not until(out):
            try:
                m = await asyncio.wait_for(ws.recv(), timeout=max(0.1, deadline - time.monotonic()))
            except (asyncio.TimeoutError, websockets.ConnectionClosed):
                break
            if isinstance(m, str):
                d = json.loads(m)
                if d["op"] == "serverInfo":
                    out.info = d
                elif d["op"] == "advertise":
                    subs = []
                    for c in d["channels"]:
                        out.channels[c["topic"]] = c
                        if c["topic"] in topics and c["topic"] not in subscribed.values():
                            sid = len(subscribed) + 1
                            subscribed[sid] = c["topic"]
                            subs.append({"id": sid, "channelId": c["id"]})
                            if c["schemaName"] == "foxglove.SceneUpdate":
                                classes[c["topic"]] = scene_class(c["schema"])
                    if subs:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                continue
            if m[0] == 5 and len(m) >= 15 and m[14] and out.seek_ack is None:
                out.seek_ack = len(out.scenes)   # playback state (opcode 5) with did_seek set
            if m[0] != 1:            # 1 = message data; 2 = time, 5 = playback state ...
                continue
            sid, log_time = struct.unpack_from("<IQ", m, 1)
            topic = subscribed[sid]
            payload = m[13:]
            out.counts[topic] = out.counts.get(topic, 0) + 1
            if topic == "/view/scene":
                out.scenes.append((log_time, classes[topic].FromString(payload)))
            elif topic == "/view/intestine":
                out.intestine.append(classes[topic].FromString(payload))
            elif topic == "/view/state":
                out.plots.append(json.loads(payload))
            if control is not None:
                req = control(out)
                if req is not None:
                    await ws.send(req)


def collect(url: str, **kw) -> Collected:
    out = Collected()
    asyncio.run(_collect(url, out, **kw))
    return out


def playback_request(play: bool, speed: float, seek_ns: int | None, rid: str = "t") -> bytes:
    """Client binary opcode 3: command u8 (0 play, 1 pause), speed f32, had_seek u8,
    seek_time u64, request_id (u32 length + utf-8)."""
    r = rid.encode()
    return (bytes([3, 0 if play else 1]) + struct.pack("<f", speed)
            + bytes([1 if seek_ns is not None else 0]) + struct.pack("<Q", seek_ns or 0)
            + struct.pack("<I", len(r)) + r)


def entity(update, eid: str):
    return next(e for e in update.entities if e.id == eid)


def capsule_x(update) -> tuple[int, float]:
    cap = entity(update, "capsule")
    return cap.timestamp.seconds * 1_000_000_000 + cap.timestamp.nanos, cap.spheres[0].pose.position.x


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def bag_state(bag: Path):
    import capsule_bag
    b = capsule_bag.load(bag, topics=["/capsule/state_batch"])["/capsule/state_batch"]
    ts = np.round(np.asarray(b["t"]) * 1e9).astype(np.int64)
    return ts, np.asarray(b["x_c"]), b


def assert_scenes_match_bag(scenes, ts, x_c) -> int:
    """Every scene's capsule head is the bag's x_c at the scene's stamp (exactly: the same
    float64 through the protobuf double); returns how many were compared."""
    assert scenes
    for log_time, up in scenes:
        t_ns, x = capsule_x(up)
        assert log_time == t_ns
        i = int(np.searchsorted(ts, t_ns))
        assert i < len(ts) and ts[i] == t_ns, f"scene stamp {t_ns} ns is not a recorded sample"
        assert x == x_c[i], (t_ns, x, x_c[i])
    return len(scenes)


# --- pure scene functions ------------------------------------------------------------------

SAMPLE = dict(t=1.2345, x_c=0.0123, v_c=0.02, x_r=0.9e-3, f_e=0.15, f_b=-0.08, mode=9,
              fold_contact=True, amplitude=0.2, frequency=12.0)


def test_capsule_scene_geometry():
    cp = CapsuleParams()
    s = sc.capsule_scene(SAMPLE, cp, controller_phase="crossing", commanded=(0.2, 12.0))
    ents = {e["id"]: e for e in s["entities"]}
    assert set(ents) == {"capsule", "magnet", "gaps", "forces", "status"}
    cap = ents["capsule"]
    assert cap["timestamp"] == {"sec": 1, "nsec": 234500000}
    assert cap["spheres"][0]["pose"]["position"]["x"] == SAMPLE["x_c"]            # head at x_c
    assert cap["spheres"][1]["pose"]["position"]["x"] == pytest.approx(SAMPLE["x_c"] - cp.L)
    assert cap["cylinders"][0]["size"]["z"] == cp.L and cap["cylinders"][0]["size"]["x"] == 2 * cp.R
    mag = ents["magnet"]["cylinders"][0]["pose"]["position"]["x"]
    assert mag == pytest.approx(SAMPLE["x_c"] - cp.L / 2 + SAMPLE["x_r"])
    front, back = ents["gaps"]["cubes"]
    assert front["color"] == sc.RED and back["color"] == sc.GREY                 # mode 9: Ck1
    fe, fb = ents["forces"]["arrows"]
    assert fe["pose"]["orientation"] == sc.Q_ID                                  # F_e > 0: +x
    assert fb["pose"]["orientation"] == sc.Q_FLIP_X                              # F_b < 0: -x
    assert fe["shaft_length"] + fe["head_length"] == pytest.approx(0.15 * sc.FORCE_SCALE)
    text = ents["status"]["texts"][0]["text"]
    assert "Ck1-Vcp-Cb" in text and "crossing" in text and "A = 0.200 N" in text
    # mode Ck2 lights the back stop; zero forces draw no arrow
    s2 = sc.capsule_scene({**SAMPLE, "mode": 12, "f_e": 0.0, "f_b": 0.0}, cp)
    e2 = {e["id"]: e for e in s2["entities"]}
    assert [c["color"] for c in e2["gaps"]["cubes"]] == [sc.GREY, sc.RED]
    assert e2["forces"]["arrows"] == []
    # the SDK accepts every field (a field outside the schema raises) and encodes it
    assert len(sc.to_sdk(s).encode()) > 200
    assert sc.to_sdk(s2).encode()


def test_mode_labels():
    assert sc.mode_label(0) == "Nck-Vc0-Ncb"
    assert sc.mode_label(9) == "Ck1-Vcp-Cb"
    assert sc.mode_label(17) == "Ck2-Vcn-Cb"
    assert sc.mode_label(18) == "?18"        # the bag's label function, one table


def test_intestine_profile_is_eq1():
    folds = fm.shapes(["case3", "case5@0.07", "paper-fig2"])
    assert [f.label for f in folds] == ["case3", "paper-fig2", "case5@0.07"]
    s = sc.intestine_scene(folds, -0.02, 0.1)
    ents = {e["id"]: e for e in s["entities"]}
    wall = ents["wall"]["lines"][0]["points"]
    x = np.array([p["x"] for p in wall])
    z = np.array([p["z"] for p in wall])
    expect = np.maximum(fold_shape(x, FOLD_CASES["case3"]),
                        fold_shape(x - 0.07 + FOLD_CASES["case5"].x_b, FOLD_CASES["case5"]))
    np.testing.assert_allclose(z, expect, rtol=0, atol=1e-15)
    assert z.max() == pytest.approx(FOLD_CASES["case5"].h)
    assert np.any(np.isclose(x, FOLD_CASES["case3"].x_b)) and z[np.isclose(x, 0.01266)][0] == pytest.approx(1.6e-3)
    # the fit-only fold (paper-fig2 has no geometry) is a marked band, not a made-up profile
    band = ents["fold/1"]
    assert "cubes" in band and "no profile" in band["texts"][0]["text"]
    assert len(sc.to_sdk(s).encode()) > 1000


def test_fold_specs_and_files():
    train = fm.load_file("config/sim/fold_train.yaml")
    assert [(f.label, f.x_b) for f in train] == [("case2", 0.01266), ("case3@0.04", 0.04), ("case5@0.07", 0.07)]
    custom = fm.shapes(["x_b=0.1,h=2e-3,w=1.6e-3,E=18e3"])
    assert custom[0].h == 2e-3 and custom[0].w == 1.6e-3
    meta = {"capsule_parameters": {"/capsule_sim": "/capsule_sim:\n  ros__parameters:\n"
                                   "    fold: case4\n    folds: ['case2@0.05']\n    capsule.R: 0.006\n"}}
    shapes, cp = fm.from_bag_metadata(meta)
    assert [f.label for f in shapes] == ["case4", "case2@0.05"] and cp.R == 0.006
    assert fm.from_bag_metadata({}) is None
    with pytest.raises(fm.FoldSpecError, match="case9"):
        fm.shapes(["case9"])


# --- the live run: demo --view, a protocol client and a headless browser ------------------

class _Reports(BaseHTTPRequestHandler):
    page = (Path(__file__).parent / "view_probe.html").read_bytes()
    reports: list = []

    def do_GET(self):  # noqa: N802
        self.send_response(200)
        self.send_header("Content-Type", "text/html")
        self.end_headers()
        self.wfile.write(self.page)

    def do_POST(self):  # noqa: N802
        n = int(self.headers.get("Content-Length", 0))
        type(self).reports.append(json.loads(self.rfile.read(n)))
        self.send_response(204)
        self.end_headers()

    def log_message(self, *a):
        pass


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    """A real-time demo (case 3, 4 s of model time) with --view; while it runs, the Python
    client collects scenes and plots and (if Chromium is installed) the probe page reports."""
    bag = tmp_path_factory.mktemp("view") / "demo"
    port = free_port()
    procs = ProcessTracker()
    http = None
    try:
        argv = [CAPSULE, "demo", "--fold", "case3", "--duration", "4", "--json", "-o", str(bag)]
        demo = procs.start(argv + ["--view", "--view-port", str(port)], name="demo")
        url = demo.wait_for_line(r"view: READY (ws://127\.0\.0\.1:\d+)", timeout=120).group(1)
        browser = None
        if CHROMIUM:
            _Reports.reports = []
            http = ThreadingHTTPServer(("127.0.0.1", 0), _Reports)
            threading.Thread(target=http.serve_forever, daemon=True).start()
            page = f"http://127.0.0.1:{http.server_address[1]}/?ws={url}&ms=2000"
            browser = procs.start([CHROMIUM, "--headless=new", "--no-sandbox", "--disable-gpu",
                                   "--no-first-run", "--disable-dev-shm-usage",
                                   f"--user-data-dir={bag.parent / 'chromium'}", page], name="chromium")
        got = collect(url, topics=["/view/scene", "/view/state", "/view/intestine", "/controller/status"],
                      until=lambda o: not demo.alive, timeout=90)   # until the demo has ended
        rc = demo.wait(timeout=120)
        if browser is not None:
            deadline = time.monotonic() + 20
            while not _Reports.reports and time.monotonic() < deadline and browser.alive:
                time.sleep(0.2)
            browser.stop()
        result = json.loads(demo.lines[-1]) if demo.lines and demo.lines[-1].startswith("{") else {}
        yield {"rc": rc, "got": got, "bag": bag, "result": result, "out": demo.output(tail=40),
               "reports": list(_Reports.reports), "browser": browser}
    finally:
        if http is not None:
            http.shutdown()
        procs.close()


@pytest.mark.timeout(200)
def test_live_view_scene_equals_recorded_x_c(live_run):
    got = live_run["got"]
    assert live_run["rc"] == 0, live_run["out"]
    assert got.info is not None and got.info["op"] == "serverInfo"
    assert {"/view/scene", "/view/state", "/view/intestine", "/view/tf", "/view/controller",
            "/controller/status", "/capsule/state"} <= set(got.channels)
    assert got.channels["/controller/status"]["encoding"] == "cdr"
    assert got.channels["/controller/status"]["schemaEncoding"] == "ros2msg"
    ts, x_c, _ = bag_state(live_run["bag"])
    n = assert_scenes_match_bag(got.scenes, ts, x_c)
    assert n >= 30, f"only {n} scenes in a 4 s real-time run"
    # scene rate <= 60 per second of model time (real time: wall ~ model)
    stamps = np.array([t for t, _ in got.scenes]) * 1e-9
    assert len(stamps) / max(stamps[-1] - stamps[0], 1e-9) <= 61.0
    # plots: decimated batches, each row the recorded sample
    rows = got.plots
    assert len(rows) > 500
    idx = np.searchsorted(ts, [sc.stamp_ns(r["timestamp"]) for r in rows])
    assert np.array_equal(np.array([r["x_c"] for r in rows]), x_c[idx])
    # the fold drawn from case 3's geometry
    fold = entity(got.intestine[-1], "fold/0")
    assert max(p.z for p in fold.lines[0].points) == pytest.approx(FOLD_CASES["case3"].h)
    assert got.counts.get("/controller/status", 0) > 10


@pytest.mark.timeout(200)
def test_live_view_leaves_the_bag_lossless(live_run):
    res = live_run["result"]
    assert live_run["rc"] == 0, live_run["out"]
    assert res.get("lossless") is True and res.get("sequence_gaps") == {}, res
    assert res.get("crossed") is True, res
    import capsule_bag
    b = capsule_bag.load(live_run["bag"], topics=["/capsule/state_batch"])["/capsule/state_batch"]
    seq = np.asarray(b["seq"])
    assert np.array_equal(seq, np.arange(len(seq)))            # every sample, in order
    assert len(seq) == int(round(4.0 / float(b.messages["dt"][0]))) + 1


@pytest.mark.timeout(200)
def test_headless_chromium_page_gets_channels_and_messages(live_run):
    if not CHROMIUM:
        pytest.skip("chromium not installed (apt-get install chromium): the browser probe cannot run")
    reports = live_run["reports"]
    assert reports, f"the page reported nothing; browser output:\n{live_run['browser'].output(tail=30)}"
    r = reports[0]
    assert r["subprotocol"] == SUBPROTOCOL and r["server"] == "capsule view"
    assert {"/view/scene", "/view/state", "/view/intestine"} <= set(r["channels"])
    assert r["counts"].get("/view/scene", 0) > 10 and r["counts"].get("/view/state", 0) > 100, r


# --- view BAG ------------------------------------------------------------------------------

@pytest.mark.timeout(120)
def test_view_bag_scene_equals_bag_and_seeks(live_run, ros_procs):
    bag = live_run["bag"]
    ts, x_c, _ = bag_state(bag)
    v = ros_procs.start([CAPSULE, "view", str(bag), "--port", "0", "--fold", "case3", "--rate", "2"])
    url = v.wait_for_line(r"view: READY (ws://127\.0\.0\.1:\d+)", timeout=60).group(1)
    seek_to = int(ts[len(ts) // 2])
    state = {"sent": False}

    def control(o: Collected):
        if len(o.scenes) >= 20 and not state["sent"]:
            state["sent"] = True
            state["at"] = len(o.scenes)
            return playback_request(True, 2.0, seek_to)
        return None

    got = collect(url, topics=["/view/scene", "/view/state", "/view/intestine"],
                  until=lambda o: o.seek_ack is not None and len(o.scenes) >= o.seek_ack + 20 and o.intestine,
                  control=control, timeout=60)
    assert got.info["capabilities"] and "playbackControl" in got.info["capabilities"]
    assert got.info["dataStartTime"] == {"sec": 0, "nsec": 0}
    assert sc.stamp_ns(got.info["dataEndTime"]) == ts[-1]
    assert {"/view/scene", "/view/state", "/view/intestine", "/view/tf", "/view/controller"} <= set(got.channels)
    assert_scenes_match_bag(got.scenes, ts, x_c)
    # after the seek the timeline jumps to the requested time: every scene after the server's
    # answer (its playback state with did_seek) is at or after it, but one: the frame the player
    # had already taken the time of when the request came (BagPlayer.run draws outside its lock).
    # (Counting scenes from the request instead would count what was in flight, which grows
    # with a slow client: a loaded machine had 30 in flight.)
    assert got.seek_ack is not None and got.seek_ack >= state["at"]
    after = [capsule_x(u)[0] for _, u in got.scenes[got.seek_ack + 1:]]
    assert after and min(after) >= seek_to
    before = [capsule_x(u)[0] for _, u in got.scenes[:state["at"]]]
    assert max(before) < seek_to
    rows = got.plots
    idx = np.searchsorted(ts, [sc.stamp_ns(r["timestamp"]) for r in rows])
    assert np.array_equal(np.array([r["x_c"] for r in rows]), x_c[idx])
    fold = entity(got.intestine[0], "fold/0")
    assert max(p.z for p in fold.lines[0].points) == pytest.approx(FOLD_CASES["case3"].h)
    assert v.stop() == 0


OLD_SUBPROTOCOL = "foxglove.websocket.v1"


def test_front_door_rewrites_only_the_subprotocol_header():
    """The shim's two rewrites, by hand: an old-name-only request gains the SDK's name (the SDK
    then selects it) and its 101 names the old one back; a request offering the SDK's name, or
    no known name, is forwarded byte for byte."""
    req = (b"GET / HTTP/1.1\r\nHost: 127.0.0.1:8765\r\nUpgrade: websocket\r\n"
           b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
           b"Sec-WebSocket-Protocol: foxglove.websocket.v1\r\n\r\n")
    out, alias = subprotocol.rewrite_request(req)
    assert alias == OLD_SUBPROTOCOL
    assert subprotocol.offered(out) == [SUBPROTOCOL, OLD_SUBPROTOCOL]
    assert out.replace(b"Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n", b"", 1) == req
    resp = (b"HTTP/1.1 101 Switching Protocols\r\nconnection: Upgrade\r\n"
            b"sec-websocket-accept: s3pPLMBiTxaQ9kYGzzhZRbK+xOo=\r\n"
            b"sec-websocket-protocol: foxglove.sdk.v1\r\n\r\n")
    assert subprotocol.rewrite_response(resp, alias) == resp.replace(b"foxglove.sdk.v1", b"foxglove.websocket.v1")
    assert subprotocol.rewrite_response(resp, None) == resp
    both = req.replace(b"foxglove.websocket.v1", b"foxglove.websocket.v1, foxglove.sdk.v1")
    assert subprotocol.rewrite_request(both) == (both, None)
    other = req.replace(b"foxglove.websocket.v1", b"something.else")
    assert subprotocol.rewrite_request(other) == (other, None)


def _decode(channel: dict, payload: bytes, classes: dict):
    if channel["encoding"] == "protobuf":
        if channel["topic"] not in classes:
            classes[channel["topic"]] = message_class(channel["schema"], channel["schemaName"])
        return classes[channel["topic"]].FromString(payload)
    assert channel["encoding"] == "json", channel
    return json.loads(payload)


async def _every_channel(url: str, subprotocol_name: str, per_channel: int, timeout: float):
    """Subscribes to every advertised channel and decodes each message with the schema the
    server advertised; returns (selected subprotocol, channels, {topic: [(log_time, msg)]})."""
    got: dict[str, list] = {}
    async with websockets.connect(url, subprotocols=[subprotocol_name], max_size=None,
                                  open_timeout=10) as ws:
        channels: dict[int, dict] = {}
        by_sub: dict[int, dict] = {}
        classes: dict = {}
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if channels and all(len(got.get(c["topic"], [])) >= per_channel for c in channels.values()):
                break
            try:
                m = await asyncio.wait_for(ws.recv(), timeout=max(0.1, deadline - time.monotonic()))
            except asyncio.TimeoutError:
                break
            if isinstance(m, str):
                d = json.loads(m)
                if d["op"] == "advertise":
                    subs = []
                    for c in d["channels"]:
                        channels[c["id"]] = c
                        sid = len(by_sub) + 1
                        by_sub[sid] = c
                        subs.append({"id": sid, "channelId": c["id"]})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                continue
            if m[0] != 1:
                continue
            sid, log_time = struct.unpack_from("<IQ", m, 1)
            c = by_sub[sid]
            got.setdefault(c["topic"], []).append((log_time, _decode(c, m[13:], classes)))
        return ws.subprotocol, {c["topic"]: c for c in channels.values()}, got


@pytest.mark.timeout(120)
def test_view_bag_serves_a_client_offering_only_the_older_subprotocol_name(live_run, ros_procs):
    """A client that offers only `foxglove.websocket.v1` (@foxglove/ws-protocol, Lichtblick
    before Dec 2025) is accepted under that name and decodes every channel: scenes and the
    transform at the bag's x_c, plots the bag's samples, controller rows the bag's status."""
    bag = live_run["bag"]
    ts, x_c, _ = bag_state(bag)
    import capsule_bag
    ctl = capsule_bag.load(bag, topics=["/controller/status"])["/controller/status"].messages
    ctl_x = {int(round(float(t) * 1e9)): float(x) for t, x in zip(ctl["stamp"], ctl["x_c"])}
    v = ros_procs.start([CAPSULE, "view", str(bag), "--port", "0", "--fold", "case3", "--rate", "4"])
    url = v.wait_for_line(r"view: READY (ws://127\.0\.0\.1:\d+)", timeout=60).group(1)
    chosen, channels, got = asyncio.run(_every_channel(url, OLD_SUBPROTOCOL, per_channel=5, timeout=40))
    assert chosen == OLD_SUBPROTOCOL
    assert set(channels) == {"/view/scene", "/view/intestine", "/view/tf", "/view/state", "/view/controller"}
    assert {t: len(got.get(t, [])) >= 5 for t in channels} == {t: True for t in channels}, \
        {t: len(m) for t, m in got.items()}
    assert_scenes_match_bag(got["/view/scene"], ts, x_c)
    for log_time, tf in got["/view/tf"]:
        i = int(np.searchsorted(ts, log_time))
        assert ts[i] == log_time and tf.translation.x == x_c[i] and tf.child_frame_id == "capsule"
    idx = np.searchsorted(ts, [sc.stamp_ns(r["timestamp"]) for _, r in got["/view/state"]])
    assert np.array_equal(np.array([r["x_c"] for _, r in got["/view/state"]]), x_c[idx])
    for _, row in got["/view/controller"]:
        assert row["x_c"] == ctl_x[sc.stamp_ns(row["timestamp"])]
    fold = entity(got["/view/intestine"][0][1], "fold/0")
    assert max(p.z for p in fold.lines[0].points) == pytest.approx(FOLD_CASES["case3"].h)
    assert v.stop() == 0
    assert "Traceback" not in v.output()


async def _churn(url: str, n: int) -> list[str]:
    """n clients at once, alternating subprotocol names, each subscribing to everything and
    dropping after a few messages: even ones with a close handshake, odd ones by resetting the
    TCP connection. Returns what went wrong (nothing expected)."""
    problems: list[str] = []

    async def one(i: int) -> None:
        name = SUBPROTOCOL if i % 2 else OLD_SUBPROTOCOL
        try:
            # max_queue=None: a client that stops calling recv() with 16 messages unread has
            # websockets stop reading the socket, so its close() never sees the server end the
            # connection and waits out close_timeout (10 s each, 20 s of this test, measured)
            ws = await websockets.connect(url, subprotocols=[name], max_size=None, open_timeout=20,
                                          max_queue=None)
            if ws.subprotocol != name:
                problems.append(f"client {i}: subprotocol {ws.subprotocol}")
            seen = 0
            while seen < 3 + i % 7:
                m = await asyncio.wait_for(ws.recv(), timeout=20)
                if isinstance(m, str):
                    d = json.loads(m)
                    if d["op"] == "advertise":
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": k + 1, "channelId": c["id"]} for k, c in enumerate(d["channels"])]}))
                else:
                    seen += 1
            if i % 2:
                ws.transport.abort()            # gone without a close frame
            else:
                await ws.close()
        except Exception as exc:  # noqa: BLE001 - collected and asserted empty
            problems.append(f"client {i}: {exc.__class__.__name__}: {exc}")

    await asyncio.gather(*(one(i) for i in range(n)))
    return problems


@pytest.mark.timeout(180)
def test_view_bag_keeps_serving_while_50_clients_connect_and_drop(live_run, ros_procs):
    """50 clients connect, subscribe and drop (half abruptly) during playback, twice; then a new
    client still gets scenes equal to the bag's x_c, and the view stops with exit 0 and no
    traceback (the SDK's `Already mutably borrowed` came from a server call racing its stop)."""
    bag = live_run["bag"]
    ts, x_c, _ = bag_state(bag)
    v = ros_procs.start([CAPSULE, "view", str(bag), "--port", "0", "--fold", "case3", "--loop"])
    url = v.wait_for_line(r"view: READY (ws://127\.0\.0\.1:\d+)", timeout=60).group(1)
    for _ in range(2):
        assert asyncio.run(_churn(url, 50)) == []
    got = collect(url, topics=["/view/scene"], until=lambda o: len(o.scenes) >= 20, timeout=40)
    assert len(got.scenes) >= 20
    assert_scenes_match_bag(got.scenes, ts, x_c)
    assert v.alive
    assert v.stop() == 0
    assert "Traceback" not in v.output() and "mutably borrowed" not in v.output(), v.output(tail=30)


def test_bag_player_stops_while_playing_without_a_server_error():
    """The stop path itself, 20 times in process with 3 clients connected: the player thread
    draws frames as fast as it can (scene_rate 5000: broadcast_time every 0.2 ms) when the view
    stops. With the unguarded calls of before (no join, no lock), 5 of 20 stops raised
    `RuntimeError: Already mutably borrowed` in the player thread."""
    from websockets.sync.client import connect

    from capsule_view.server import BagPlayer, Geometry
    t = np.arange(0, 2.0, 1e-3)
    batch = {"t": t, "x_c": 1e-3 * t, "v_c": np.full_like(t, 1e-3), "x_r": np.zeros_like(t),
             "f_e": np.zeros_like(t), "f_b": np.zeros_like(t), "mode": np.zeros(len(t), dtype=np.int64)}
    errors: list[str] = []
    old_hook = threading.excepthook
    threading.excepthook = lambda a: errors.append(f"{a.exc_type.__name__}: {a.exc_value}")
    try:
        for _ in range(20):
            player = BagPlayer({"/capsule/state_batch": batch}, Geometry(), port=0, scene_rate=5000)
            frames = threading.Event()
            real_time = player.ch.time
            player.ch.time = lambda t_ns, real=real_time, ev=frames: (real(t_ns), ev.set())
            with contextlib.ExitStack() as clients:
                # max_queue=None: these clients never read, and with 16 messages unread (the
                # player's time broadcasts, 5000 a second) websockets stops reading the socket, so
                # close() never sees the server end the connection and waits out close_timeout
                # (10 s a client: 20 s of one stop, with two busy loops beside the test)
                for _ in range(3):
                    clients.enter_context(connect(f"ws://127.0.0.1:{player.port}", subprotocols=[SUBPROTOCOL],
                                                  max_queue=None))
                with player.lock:
                    player.playing = True
                th = threading.Thread(target=player.run, daemon=True)
                th.start()
                assert frames.wait(10)
                player.stop(th)
                assert not th.is_alive()
    finally:
        threading.excepthook = old_hook
    assert errors == []


def test_view_bad_input(ros_procs, tmp_path):
    p = ros_procs.start([CAPSULE, "view", str(tmp_path / "nope.mcap")])
    assert p.wait(timeout=60) == 2
    assert len(p.lines) == 1 and "no such bag" in p.lines[0] and "Traceback" not in p.output()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        p = ros_procs.start([CAPSULE, "view", "--live", "--port", str(port)])
        assert p.wait(timeout=60) == 2
    assert "in use" in p.output() and "Traceback" not in p.output(), p.output()
    p = ros_procs.start([CAPSULE, "view"])
    assert p.wait(timeout=60) == 2 and "Traceback" not in p.output()


def test_sim_view_serves_the_scene_of_the_running_simulator_and_stops_with_it(ros_procs):
    """`./capsule sim --view`: the view starts beside the node, serves its scene, and is gone
    when the simulator has run its duration."""
    port = free_port()
    sim = ros_procs.start([CAPSULE, "sim", "--fold", "case3", "--duration", "3", "--rtf", "1",
                           "--view", "--view-port", str(port)], name="sim")
    url = sim.wait_for_line(r"view: READY (ws://127\.0\.0\.1:\d+)", timeout=120).group(1)
    assert url == f"ws://127.0.0.1:{port}"
    got = collect(url, topics=["/view/scene"], until=lambda o: len(o.scenes) >= 20, timeout=60)
    assert got.error is None, got.error
    assert len(got.scenes) >= 20 and "/view/intestine" in got.channels
    assert sim.wait(timeout=60) == 0, sim.output(tail=30)
    assert "[capsule_view]: stopped" in sim.output()     # its closing log line, under its node name
    assert not sim.survivors()
