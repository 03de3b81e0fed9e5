#!/usr/bin/env python3
"""fuzz/small_mcap.py DIR: writes small MCAP seeds (1-3 KB) with the
channels every recording reader looks at (/loop/inputs, /loop/schedule,
/can/tx, a scalar, an ingest sample), zstd, lz4 and uncompressed, a few
messages to a chunk. Real recordings start with 35 channels' schemas and
chunks of hundreds of KB: the fuzzer ran 50-300 of them a second, these
thousands. Needs the PyPI `mcap` package."""
import json
import sys

from mcap.writer import CompressionType, Writer

SCHEDULE = {"model_faulted": False, "consecutive_overruns": 0, "overrun_stop": False,
            "interface_down": False, "rig_error_streak": 0, "stop_requested": False}


def messages():
    for tick in range(6):
        t = tick * 1e-3
        yield "/seat/accel", {"seq": tick, "t_s": t, "value": 0.25 * tick - 0.5}
        yield "/loop/schedule", {"tick": tick, "slot": tick, **SCHEDULE}
        yield "/can/tx", {"id": 256 + tick, "extended": False, "fd": False, "len": 8, "data": "00112233445566%02X" % tick}
        if tick == 2:
            yield "/loop/inputs", {"tick": tick, "frame": "RIG_FLOOR_ACCEL_A", "counter": 3, "values": [0.1, None, 7]}
            yield "/loop/inputs", {"tick": tick, "sensor": 2, "seq": 9, "t_s": t, "value": 3.5}
            yield "/loop/inputs", {"tick": tick, "command": 2, "seq": 4}
            yield "/ingest/floor/1/accel", {"seq": tick, "t_s": t, "value": -1.0}


def write(path, compression, chunk_size):
    with open(path, "wb") as f:
        w = Writer(f, compression=compression, chunk_size=chunk_size)
        w.start(profile="", library="roller-hil fuzz seed")
        schema = w.register_schema("roller_hil.Json", "jsonschema", b'{"type":"object"}')
        ids = {}
        for n, (topic, doc) in enumerate(messages()):
            if topic not in ids:
                ids[topic] = w.register_channel(topic, "json", schema)
            t_ns = 1_000_000 * n
            w.add_message(ids[topic], log_time=t_ns, publish_time=t_ns, data=json.dumps(doc).encode(), sequence=n)
        w.add_attachment(0, 0, "launch.toml", "application/toml", b"[session]\nscenario = \"travel\"\n")
        w.finish()


out = sys.argv[1]
write(f"{out}/small-zstd.mcap", CompressionType.ZSTD, 400)
write(f"{out}/small-lz4.mcap", CompressionType.LZ4, 400)
write(f"{out}/small-none.mcap", CompressionType.NONE, 1 << 20)
