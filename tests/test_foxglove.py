"""The Foxglove bridge (tools/foxglove_bridge.py), started for real between a flying service
and a WebSocket client that speaks Foxglove's protocol (foxglove.sdk.v1): every channel it
advertises delivers, the telemetry unchanged and valid against its JSON Schema, the 3-D
channels in Foxglove's schemas."""

import asyncio
import json
import math
import re
import signal
import struct
import subprocess

import jsonschema
import numpy as np
import pytest
import websockets
from scipy.spatial.transform import Rotation

from airship_fc.errors import AirshipFcError
from tests.mavlink_peer import finish, free_port, start, start_service, start_sitl, wait_ready, zenoh_endpoint
from tools.foxglove_bridge import NED_IN_WORLD

TELEMETRY = {"state", "reference", "errors", "observer", "wrench", "status"}
DRAWN = {"pose", "reference_pose", "path", "tf"}


async def _listen(url: str, want: set, timeout_s: float = 30.0):
    """Subscribe to every channel as it is advertised; return {topic: (channel, [payloads])}
    once every topic in ``want`` has delivered a message."""
    channels, got = {}, {}
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:
        async def loop():
            while not want <= {t.rsplit("/", 1)[1] for t, v in got.items() if v}:
                msg = await ws.recv()
                if isinstance(msg, bytes):
                    assert msg[0] == 0x01  # MessageData: subscription id, log time, payload
                    sub, t_ns = struct.unpack_from("<IQ", msg, 1)
                    got[channels[sub]["topic"]].append((t_ns, msg[13:]))
                    continue
                op = json.loads(msg)
                unknown = re.search(r"Unknown channel ID: (\d+)", op.get("message", "")) if op["op"] == "status" else None
                if unknown:  # foxglove-sdk advertises a new channel a moment before it can be subscribed
                    await asyncio.sleep(0.1)  # to (seen beside a CPU hog): ask again, as a client must
                    cid = int(unknown.group(1))
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": cid, "channelId": cid}]}))
                elif op["op"] == "advertise":
                    subs = []
                    for ch in op["channels"]:
                        channels[ch["id"]] = ch
                        got.setdefault(ch["topic"], [])
                        subs.append({"id": ch["id"], "channelId": ch["id"]})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        try:
            await asyncio.wait_for(loop(), timeout_s)
        except asyncio.TimeoutError:
            raise AssertionError(f"not every channel delivered within {timeout_s} s: "
                                 f"{ {t: len(v) for t, v in got.items()} }") from None
    return {ch["topic"]: (ch, got[ch["topic"]]) for ch in channels.values()}


@pytest.mark.e2e
def test_the_bridge_serves_every_channel_of_a_live_flight_to_a_foxglove_client():
    endpoint = zenoh_endpoint()
    port = free_port()
    sitl = start_sitl(port, "--duration", "60")
    fc = start_service(port, "--zenoh-listen", endpoint, "--duration", "40")
    bridge = start(["tools.foxglove_bridge", "--zenoh-connect", endpoint, "--port", "0"])
    try:
        # idle the line comes 0.3-0.6 s after the start; once, beside a CPU hog in the whole suite,
        # over 20 s after foxglove's own "Started server" (not reproduced alone beside a hog, 5 runs:
        # 6-7 s each): a hang bound, not a pace
        try:
            line = wait_ready(bridge, "serving ws://", timeout=120.0)
        except AirshipFcError as exc:  # seen once idle (CI, ef006da): its threads' stacks say where it waits
            bridge.send_signal(signal.SIGUSR1)
            try:  # the dump is written in the signal's handler; a SIGTERM on its heels could cut it
                bridge.communicate(timeout=3)
            except subprocess.TimeoutExpired:  # still hung, as expected: a retry loses no output
                pass
            bridge.terminate()
            raise AssertionError(f"{exc}\nthe bridge's stacks:\n{finish(bridge, timeout=10)[2]}") from None
        url = re.search(r"ws://\S+", line).group(0)
        channels = asyncio.run(_listen(url, TELEMETRY | DRAWN))
    finally:
        for p in (bridge, fc, sitl):
            p.terminate()
            finish(p)
    for topic, (ch, messages) in channels.items():
        name = topic.rsplit("/", 1)[1]
        # every periodic channel delivers; `events` is sent once per event, and a channel is
        # advertised with its first message, which a client subscribing after that never gets
        # (foxglove channels do not latch; 2 of 12 runs, idle): checked where it did deliver
        assert messages or name == "events", f"{topic} advertised but never delivered"
        if name in TELEMETRY | {"events"}:  # the sample as published, valid against the schema advertised
            assert ch["encoding"] == "json" and ch["schemaEncoding"] == "jsonschema"
            schema = json.loads(ch["schema"])
            for _, data in messages:
                payload = json.loads(data)
                jsonschema.validate(payload, schema)
                assert payload["topic"] == name
        else:
            assert ch["schemaName"] == {"pose": "foxglove.PoseInFrame", "reference_pose": "foxglove.PoseInFrame",
                                        "path": "foxglove.PosesInFrame", "tf": "foxglove.FrameTransforms"}[name]
    # log times follow the samples' step clock (t_s) on one epoch, not the wall clock of arrival
    state = channels["airship/1/state"][1]
    log_s = np.array([t for t, _ in state], dtype=np.int64) - state[0][0]
    t_s = np.array([json.loads(data)["t_s"] for _, data in state]) - json.loads(state[0][1])["t_s"]
    assert len(state) > 3 and np.all(np.abs(log_s * 1e-9 - t_s) < 1e-6), (log_s, t_s)


@pytest.mark.unit
def test_the_world_frame_is_east_north_up_over_ned():
    """world -> ned: a vector north in NED is +y in the 3-D panel's world, east +x, down -z."""
    w, x, y, z = NED_IN_WORLD
    r = Rotation.from_quat([x, y, z, w])
    np.testing.assert_allclose(r.apply([[1, 0, 0], [0, 1, 0], [0, 0, 1]]), [[0, 1, 0], [1, 0, 0], [0, 0, -1]],
                               atol=1e-15)
    assert math.isclose(w * w + x * x + y * y + z * z, 1.0)
