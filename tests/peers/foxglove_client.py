"""A headless Foxglove WebSocket client (PyPI `websockets`) for
tests/foxglove.rs: connects with the `foxglove.sdk.v1` subprotocol, reads
`serverInfo` and `advertise`, subscribes to one topic and decodes the binary
message frames (opcode 1, u32 subscription id, u64 log time, payload).

usage: foxglove_client.py PORT TOPIC SECONDS

Retries the connection for up to 20 s (the server may not be up yet), then
reads until the server closes or SECONDS pass, and prints one JSON document:
{"server": name, "topics": [...], "messages": n, "span_s": log-time span,
 "rate_hz": n / span, "values": {seq: value}}.
"""
import asyncio
import json
import struct
import sys
import time

import websockets

port, topic, seconds = int(sys.argv[1]), sys.argv[2], float(sys.argv[3])


async def connect():
    deadline = time.monotonic() + 20
    while True:
        try:
            return await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], max_size=None)
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.05)


async def main():
    ws = await connect()
    assert ws.subprotocol == "foxglove.sdk.v1", ws.subprotocol
    server, topics, sub = None, [], None
    values, times = {}, []
    end = time.monotonic() + seconds
    try:
        while time.monotonic() < end:
            try:
                msg = await asyncio.wait_for(ws.recv(), timeout=max(0.05, end - time.monotonic()))
            except asyncio.TimeoutError:
                break
            if isinstance(msg, str):
                doc = json.loads(msg)
                if doc.get("op") == "serverInfo":
                    server = doc.get("name")
                elif doc.get("op") == "advertise":
                    for ch in doc["channels"]:
                        topics.append(ch["topic"])
                        if ch["topic"] == topic and sub is None:
                            assert ch["encoding"] == "json" and ch["schemaName"], ch
                            sub = 1
                            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": sub, "channelId": ch["id"]}]}))
                continue
            op, sid, log_time = struct.unpack_from("<BIQ", msg, 0)
            if op != 1 or sid != sub:
                continue
            doc = json.loads(msg[13:])
            values[str(doc["seq"])] = doc["value"]
            times.append(log_time)
    except websockets.ConnectionClosed:
        pass
    span = (times[-1] - times[0]) / 1e9 if len(times) > 1 else 0.0
    print(json.dumps({"server": server, "topics": topics, "messages": len(times), "span_s": span,
                      "rate_hz": (len(times) - 1) / span if span > 0 else 0.0, "values": values}))


asyncio.run(main())
