#!/usr/bin/env python3
"""The baseline of `fowm convert bench`: the same LeRobot data rows fowm writes, produced by a
plain Python writer (python `mcap` to read, Pillow to decode, resize and encode PNG, pyarrow to
write), so the Rust converter's speed is measured against the obvious alternative.

Rows follow fowm's rule: action k with the latest frame of each camera and the latest
proprioception logged at or before it, and the reward and success of the detection of step k + 1.
Images are area-resized (Pillow's BOX filter) and written as PNG at zlib level 1, the fast end, as
fowm's own fast PNG setting. One parquet file, snappy, one row group per episode.

Usage: bench-pyarrow-writer.py --files FILES.json --out DIR --size N
Prints {"frames": rows written, "seconds": time from the first read to the closed file}.
"""
import argparse
import bisect
import io
import json
import os
import time

import pyarrow as pa
import pyarrow.parquet as pq
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from PIL import Image

ap = argparse.ArgumentParser()
ap.add_argument("--files", required=True)
ap.add_argument("--out", required=True)
ap.add_argument("--size", type=int, required=True)
args = ap.parse_args()
files = json.load(open(args.files))
size = args.size
fps = 5.0

start = time.perf_counter()
protobuf = DecoderFactory()
writer = None
frames = 0
index = 0
os.makedirs(args.out, exist_ok=True)
for e, path in enumerate(files):
    images, proprio, actions, detections = {}, [], {}, {}
    decoders = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            t = message.log_time
            topic = channel.topic
            if topic.endswith("/image"):
                dec = decoders.get(channel.id)
                if dec is None:
                    dec = decoders[channel.id] = protobuf.decoder_for(channel.message_encoding, schema)
                images.setdefault(topic[1:-len("/image")], []).append((t, dec(message.data).data))
            elif topic == "/observation/proprio":
                proprio.append((t, json.loads(message.data)["state"]))
            elif topic == "/robot/action":
                v = json.loads(message.data)
                actions[v["step"]] = (t, v["action"])
            elif topic == "/detection":
                v = json.loads(message.data)
                detections[v["step"]] = (v["reward"], v["success"])
    cams = sorted(images)
    for c in cams:
        images[c].sort(key=lambda x: x[0])
    proprio.sort(key=lambda x: x[0])
    ptimes = [p[0] for p in proprio]
    itimes = {c: [x[0] for x in images[c]] for c in cams}
    cols = {"observation.state": [], "action": [], "next.reward": [], "next.done": [], "next.success": []}
    pngs = {c: [] for c in cams}
    steps = [k for k in sorted(actions) if k + 1 in detections]
    for n, k in enumerate(steps):
        t, a = actions[k]
        cols["observation.state"].append(proprio[bisect.bisect_right(ptimes, t) - 1][1])
        cols["action"].append(a)
        r, ok = detections[k + 1]
        cols["next.reward"].append(r)
        cols["next.done"].append(n + 1 == len(steps))
        cols["next.success"].append(ok)
        for c in cams:
            jpeg = images[c][bisect.bisect_right(itimes[c], t) - 1][1]
            img = Image.open(io.BytesIO(jpeg)).convert("RGB")
            if img.size != (size, size):
                img = img.resize((size, size), Image.BOX)
            buf = io.BytesIO()
            img.save(buf, format="PNG", compress_level=1)
            pngs[c].append({"bytes": buf.getvalue(), "path": None})
    n = len(steps)
    sd, ad = len(cols["observation.state"][0]), len(cols["action"][0])
    arrays = {
        "observation.state": pa.array(cols["observation.state"], type=pa.list_(pa.float32(), sd)),
        "action": pa.array(cols["action"], type=pa.list_(pa.float32(), ad)),
        "next.reward": pa.array(cols["next.reward"], type=pa.float32()),
        "next.done": pa.array(cols["next.done"], type=pa.bool_()),
        "next.success": pa.array(cols["next.success"], type=pa.bool_()),
    }
    for c in cams:
        arrays[f"observation.images.{c}"] = pa.array(pngs[c], type=pa.struct([("bytes", pa.binary()), ("path", pa.string())]))
    arrays["timestamp"] = pa.array([k / fps for k in range(n)], type=pa.float32())
    arrays["frame_index"] = pa.array(range(n), type=pa.int64())
    arrays["episode_index"] = pa.array([e] * n, type=pa.int64())
    arrays["index"] = pa.array(range(index, index + n), type=pa.int64())
    arrays["task_index"] = pa.array([0] * n, type=pa.int64())
    table = pa.table(arrays)
    if writer is None:
        writer = pq.ParquetWriter(os.path.join(args.out, "file-000.parquet"), table.schema, compression="snappy")
    writer.write_table(table)
    frames += n
    index += n
if writer is not None:
    writer.close()
print(json.dumps({"frames": frames, "seconds": time.perf_counter() - start}))
