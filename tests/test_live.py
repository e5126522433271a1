"""The fleet in Foxglove: `pathsync up --live` seen by a Foxglove WebSocket client, and the scene in recording.mcap.

Real parts only: a real paper fleet (router, recorder, live view, four agents) on loopback,
a WebSocket client speaking "foxglove.websocket.v1", and protobuf decoding from the schema
the server advertises (or the recording holds).  Run it under the heavy-run lock.
"""

from __future__ import annotations

import asyncio
import base64
import io
import json
import math
import struct
import subprocess
import time
from pathlib import Path

import pytest

pytest.importorskip("foxglove")
websockets = pytest.importorskip("websockets")
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory  # noqa: E402
from mcap.reader import make_reader  # noqa: E402

from fleetutil import REPO, pathsync  # noqa: E402
from sim.fleet.launcher import free_port  # noqa: E402
from sim.fleet.live import host_port  # noqa: E402
from sim.results.recording import read_recording  # noqa: E402

PAPER = "scenarios/paper.toml"
ROBOTS = ("r1", "r2", "r3", "r4")
# foxglove-sdk 0.30 speaks "foxglove.sdk.v1", the successor of "foxglove.websocket.v1" with the same
# JSON control messages and binary message frames; a client offers both, as Foxglove does
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


def message_class(fds_bytes: bytes, name: str):
    """The protobuf class of `name` from a serialized FileDescriptorSet (what Foxglove schemas carry)."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(fds_bytes)
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


def robots_of(update) -> dict[str, dict]:
    """robot id -> arrow pose, label and metadata, from a decoded foxglove.SceneUpdate."""
    out = {}
    for e in update.entities:
        if not e.id.startswith("robot/"):
            continue
        meta = {kv.key: kv.value for kv in e.metadata}
        (arrow,) = e.arrows
        q = arrow.pose.orientation
        out[e.id[len("robot/"):]] = {"x": arrow.pose.position.x, "y": arrow.pose.position.y,
                                     "psi": 2.0 * math.atan2(q.z, q.w), "seq": int(meta["seq"]),
                                     "t": float(meta["t"]), "label": e.texts[0].text, "frame": e.frame_id}
    return out


async def watch_scene(port: int, seconds: float, connect_timeout_s: float = 90.0) -> tuple[list, dict, list]:
    """Connect (retrying until the server is up), subscribe to /scene and /robots/r1/plot, collect messages."""
    deadline = time.monotonic() + connect_timeout_s
    while True:
        try:
            ws = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS, max_size=None)
            break
        except (OSError, websockets.exceptions.InvalidHandshake):
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.2)
    async with ws:
        assert ws.subprotocol in SUBPROTOCOLS
        channels: dict[str, dict] = {}
        info = None
        while "/scene" not in channels or "/robots/r1/plot" not in channels:
            msg = json.loads(await asyncio.wait_for(ws.recv(), 30))
            if msg["op"] == "serverInfo":
                info = msg
            elif msg["op"] == "advertise":
                channels.update({c["topic"]: c for c in msg["channels"]})
        assert info is not None
        scene, plot = channels["/scene"], channels["/robots/r1/plot"]
        assert scene["encoding"] == "protobuf" and scene["schemaName"] == "foxglove.SceneUpdate"
        cls = message_class(base64.b64decode(scene["schema"]), "foxglove.SceneUpdate")
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": 1, "channelId": scene["id"]}, {"id": 2, "channelId": plot["id"]}]}))
        updates, plots = [], []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                data = await asyncio.wait_for(ws.recv(), 5)
            except asyncio.TimeoutError:
                break
            if isinstance(data, str):
                continue
            assert data[0] == 0x01  # MessageData: opcode, subscription id (u32), log time (u64 ns), payload
            sub, log_ns = struct.unpack_from("<IQ", data, 1)
            payload = data[13:]
            if sub == 1:
                updates.append((log_ns, time.time_ns(), cls.FromString(payload)))
            elif sub == 2:
                plots.append(json.loads(payload))
        return updates, scene, plots


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    """A paper fleet at time scale 5 for 30 simulated s with --live, watched by a client for 4 s."""
    out = tmp_path_factory.mktemp("live") / "run"
    port = free_port()
    proc = subprocess.Popen(pathsync("up", PAPER, "--out", str(out), "--time-scale", "5", "--duration", "30",
                                     "--no-compare", "--live", f"127.0.0.1:{port}"),
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        updates, scene, plots = asyncio.run(watch_scene(port, 4.0))
        output, _ = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert proc.returncode == 0, output.decode(errors="replace")
    return out, updates, plots


def test_a_live_client_sees_the_four_robots_where_their_telemetry_puts_them(live_run):
    out, updates, plots = live_run
    rec = read_recording(out / "recording.mcap")
    tel = {r: {s["seq"]: s for s in rec.telemetry[r]} for r in ROBOTS}
    full = [(log_ns, rx_ns, robots_of(u)) for log_ns, rx_ns, u in updates if len(robots_of(u)) == 4]
    assert len(full) >= 20, f"{len(full)} scene updates with 4 robots in 4 s (10 Hz expected)"
    for log_ns, rx_ns, robots in full:
        assert set(robots) == set(ROBOTS)
        assert abs(rx_ns - log_ns) < 1e9  # received while the fleet runs, not replayed later
        times = []
        for r, got in robots.items():
            sample = tel[r][got["seq"]]  # the very sample the robot published and the recorder kept
            assert (got["x"], got["y"], got["t"]) == (sample["x"], sample["y"], sample["t"]), r
            assert math.isclose(math.remainder(got["psi"] - sample["psi"], 2 * math.pi), 0.0, abs_tol=1e-9), r
            assert got["label"] == r and got["frame"] == "world"
            times.append(got["t"])
        # one update holds each robot's latest sample: they are of the same moment, give or take what
        # 1/10 s of wall time at time scale 5 and the telemetry period allow
        assert max(times) - min(times) < 5 / 10 + 0.1, times
    # the robots move: later updates show later simulated times
    assert full[-1][2]["r1"]["t"] > full[0][2]["r1"]["t"] + 5.0
    assert len(plots) >= 20 and {"t", "s", "gamma_minus_mean", "v", "vd", "x1", "y1", "psi1"} <= set(plots[-1])


def channels_of(path: Path) -> dict[str, tuple[str, str, str]]:
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    return {c.topic: (c.message_encoding, summary.schemas[c.schema_id].name, summary.schemas[c.schema_id].encoding)
            for c in summary.channels.values()}


def test_the_recording_holds_the_scene_and_every_json_channel(live_run):
    out, _, _ = live_run
    ch = channels_of(out / "recording.mcap")
    assert ch["/scene"] == ("protobuf", "foxglove.SceneUpdate", "protobuf")
    assert ch["/log"] == ("protobuf", "foxglove.Log", "protobuf")
    for r in ROBOTS:
        assert ch[f"/robots/{r}/plot"] == ("json", "pathsync.Plot", "jsonschema")
        assert ch[f"pathsync/paper/{r}/s"] == ("json", "pathsync.S", "jsonschema")
        assert ch[f"pathsync/paper/{r}/telemetry"] == ("json", "pathsync.Telemetry", "jsonschema")
    assert ch["pathsync/paper/events"] == ("json", "pathsync.Event", "jsonschema")
    assert ch["pathsync/paper/alive"] == ("json", "pathsync.Liveliness", "jsonschema")
    # the recorded scene decodes, and its robots are where the recorded telemetry says
    rec = read_recording(out / "recording.mcap")
    tel = {r: {s["seq"]: s for s in rec.telemetry[r]} for r in ROBOTS}
    with open(out / "recording.mcap", "rb") as fh:
        reader = make_reader(fh)
        n, paths, logs = 0, 0, []
        for schema, channel, msg in reader.iter_messages(topics=["/scene", "/log"]):
            cls = message_class(schema.data, schema.name)
            m = cls.FromString(msg.data)
            if channel.topic == "/log":
                logs.append(m.message)
                continue
            paths += any(e.id == "paths" and len(e.lines) == 4 for e in m.entities)
            robots = robots_of(m)
            for r, got in robots.items():
                assert (got["x"], got["y"]) == (tel[r][got["seq"]]["x"], tel[r][got["seq"]]["y"])
            n += len(robots) == 4
    assert n >= 50 and paths >= 2  # 10 Hz over ~6 s of wall time; the paths again every 2 s
    assert any("start" in line for line in logs), logs[:5]


def test_export_still_works_on_a_recording_with_the_scene(live_run, tmp_path):
    out, _, _ = live_run
    csv = tmp_path / "again.csv"
    res = subprocess.run(pathsync("export", str(out / "recording.mcap"), "--csv", str(csv)), cwd=REPO,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert csv.read_text() == (out / "timeseries.csv").read_text()


@pytest.mark.parametrize("text, want", [("127.0.0.1:8765", ("127.0.0.1", 8765)), ("localhost:1", ("localhost", 1)),
                                        ("[::1]:9000", ("[::1]", 9000))])
def test_host_port(text, want):
    assert host_port(text) == want


@pytest.mark.parametrize("text", ["8765", ":8765", "127.0.0.1:", "127.0.0.1:0", "127.0.0.1:65536", "h:x"])
def test_host_port_refuses(text):
    import argparse

    with pytest.raises(argparse.ArgumentTypeError, match=r"expected HOST:PORT with a port in 1\.\.65535, got"):
        host_port(text)


@pytest.mark.parametrize("extra, message", [
    (["--live", "nowhere"], "pathsync up: --live: expected HOST:PORT with a port in 1..65535, got 'nowhere'"),
    (["--live", "--mode", "peer"], "pathsync up: --live: works in client mode without --secure only"),
])
def test_up_live_bad_options(tmp_path, extra, message):
    res = subprocess.run(pathsync("up", PAPER, "--out", str(tmp_path / "x"), *extra), cwd=REPO, capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 2 and res.stderr.strip() == message and "Traceback" not in res.stderr


def test_the_shipped_layout_is_up_to_date_and_names_the_recorded_topics():
    from sim.fleet.layout import foxglove_layout
    from sim.fleet.scene import PLOT_FIELDS, plot_topic

    shipped = (REPO / "docs" / "foxglove-layout.json").read_text()
    assert shipped == foxglove_layout(ROBOTS, centre=(0.0, 5.0)), "regenerate: python -m sim.fleet.layout scenarios/paper.toml"
    panels = []

    def walk(node):
        if isinstance(node, dict):
            if node.get("type") == "panel":
                panels.append(node)
            for v in node.values():
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)

    walk(json.loads(shipped))
    kinds = sorted(p["panelType"] for p in panels)
    assert kinds == ["Log", "Plot", "Plot", "Plot", "ThreeDee"]
    (three,) = [p for p in panels if p["panelType"] == "ThreeDee"]
    assert three["config"]["topics"] == {"/scene": {"visible": True}} and three["config"]["followTf"] == "world"
    (log,) = [p for p in panels if p["panelType"] == "Log"]
    assert log["config"]["topicToRender"] == "/log"
    values = [s["value"] for p in panels if p["panelType"] == "Plot" for s in p["config"]["paths"]]
    assert values and all(v.rsplit(".", 1)[0] in {plot_topic(r) for r in ROBOTS} and v.rsplit(".", 1)[1] in PLOT_FIELDS
                          for v in values)


def test_the_recorder_writes_the_scene_of_the_telemetry_it_receives():
    """The recorder's scene channels in memory, from hand-made telemetry: what the file says is what came in."""
    import msgpack

    from sim.fleet.recorder import Recorder
    from sim.scenario import load_scenario

    buf = io.BytesIO()
    rec = Recorder("paper", buf)
    rec.add_scene(load_scenario(REPO / PAPER))
    sent = {}
    for k, r in enumerate(ROBOTS):
        sent[r] = {"id": r, "seq": 10 + k, "t": 0.2, "x": 1.5 * k, "y": -2.0 + k, "psi": 0.1 * k - 3.0, "s": 0.4,
                   "gamma": 0.01 * k, "x1": 0.0, "y1": 0.1, "psi1": 0.0, "v": 2.0, "vd": 2.1}
        rec.on_sample(f"pathsync/paper/{r}/telemetry", msgpack.packb(sent[r]), 1_000_000_000)
    rec.on_sample("pathsync/paper/events", msgpack.packb({"t": 0.2, "kind": "crash", "robot": "r2", "detail": "SIGKILL",
                                                          "by": "launcher"}), 1_000_000_000)
    rec.scene.tick(2_000_000_000)
    rec.scene.tick(2_050_000_000)  # within SCENE_S and nothing new: no second update
    rec.finish()
    buf.seek(0)
    scenes, logs, plots = [], [], {}
    for schema, channel, msg in make_reader(buf).iter_messages():
        if channel.topic == "/scene":
            scenes.append(message_class(schema.data, schema.name).FromString(msg.data))
        elif channel.topic == "/log":
            logs.append(message_class(schema.data, schema.name).FromString(msg.data))
        elif channel.topic.startswith("/robots/"):
            plots[channel.topic] = json.loads(msg.data)
    assert len(scenes) == 2 and [e.id for e in scenes[0].entities] == ["paths"]
    assert [len(ln.points) for ln in scenes[0].entities[0].lines] == [399] * 4  # closed circles: a line loop each
    robots = robots_of(scenes[1])
    assert set(robots) == set(ROBOTS)
    for r, got in robots.items():
        assert (got["x"], got["y"], got["seq"], got["t"]) == (sent[r]["x"], sent[r]["y"], sent[r]["seq"], sent[r]["t"])
        assert math.isclose(got["psi"], sent[r]["psi"], abs_tol=1e-12)
    (formation,) = [e for e in scenes[1].entities if e.id == "formation"]
    assert [(p.x, p.y) for p in formation.lines[0].points] == [(sent[r]["x"], sent[r]["y"]) for r in ROBOTS]
    assert [m.message for m in logs] == ["[t = 0.20 s] crash r2: SIGKILL"]
    assert plots["/robots/r3/plot"]["gamma_minus_mean"] == pytest.approx(0.02 - 0.015)


def test_live_on_a_port_in_use_says_so_in_one_line():
    import socket
    import sys

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        res = subprocess.run([sys.executable, "-m", "sim.cli", "live", "--fleet", "x", "--connect",
                              f"tcp/127.0.0.1:{free_port()}", "--listen", f"127.0.0.1:{port}"], cwd=REPO,
                             capture_output=True, text=True, timeout=60)
    assert res.returncode == 1
    assert res.stderr.startswith(f"pathsync live: cannot listen on 127.0.0.1:{port}: ") and "Traceback" not in res.stderr
    assert res.stderr.count("\n") == 1
