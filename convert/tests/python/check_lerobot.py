"""Loads a dataset fowm exported with LeRobot itself (offline) and compares what LeRobot returns
with what fowm says it wrote (a JSON file of expected values made from the episode files).

Usage: check_lerobot.py DATASET EXPECTED.json
Run with HF_HUB_OFFLINE=1 HF_DATASETS_OFFLINE=1 HF_DATASETS_CACHE=<tmp> and LEROBOT_HOME unset.
Exits non-zero with a message naming the first mismatch.
"""
import hashlib
import json
import sys

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import torch
from lerobot.datasets import LeRobotDataset, LeRobotDatasetMetadata
from clean_exit import fail, finish

root, expected_path = sys.argv[1], sys.argv[2]
exp = json.load(open(expected_path))
rows = exp["rows"]
episodes = exp["episodes"]
cameras = exp["cameras"]


def pixels_hash(t):
    # LeRobot hands images over as float32 CHW in [0, 1]; PNG is lossless, so x*255 is exact.
    a = (t * 255.0).round().to(torch.uint8).permute(1, 2, 0).contiguous().numpy()
    return hashlib.sha256(a.tobytes()).hexdigest()


# The files as pyarrow and pandas see them.
tasks = pd.read_parquet(f"{root}/meta/tasks.parquet")
if tasks.index.name != "task" or list(tasks.index) != exp["tasks"]:
    fail(f"tasks.parquet index {tasks.index.name}={list(tasks.index)}, expected task={exp['tasks']}")
schema = pq.read_schema(f"{root}/data/chunk-000/file-000.parquet")
if not pa.types.is_fixed_size_list(schema.field("observation.state").type):
    fail(f"observation.state is {schema.field('observation.state').type}")
for name, want in [("next.reward", pa.float32()), ("next.done", pa.bool_()), ("index", pa.int64()), ("timestamp", pa.float32())]:
    if schema.field(name).type != want:
        fail(f"{name} is {schema.field(name).type}, expected {want}")

meta = LeRobotDatasetMetadata("local/fowm", root=root)
fps = meta.fps
if fps != exp["fps"]:
    fail(f"fps {fps} != {exp['fps']}")
ds = LeRobotDataset("local/fowm", root=root, video_backend="pyav")
if len(ds) != len(rows) or ds.num_episodes != len(episodes):
    fail(f"len {len(ds)} episodes {ds.num_episodes}, expected {len(rows)} and {len(episodes)}")
if len(ds) != ds.meta.total_frames or ds.num_episodes != ds.meta.total_episodes:
    fail("len() or num_episodes disagree with info.json")

episode_of = {}
for e in episodes:
    for k in range(e["length"]):
        episode_of[e["from"] + k] = (e, k)


def compare(item, i, where):
    e, k = episode_of[i]
    r = rows[i]
    if int(item["index"]) != i or int(item["episode_index"]) != e["index"] or int(item["frame_index"]) != k:
        fail(f"{where}: index/episode/frame {int(item['index'])}/{int(item['episode_index'])}/{int(item['frame_index'])}, expected {i}/{e['index']}/{k}")
    if not isinstance(item["task"], str) or item["task"] != e["task"]:
        fail(f"{where}: task {item['task']!r}, expected {e['task']!r}")
    if abs(float(item["timestamp"]) - k / fps) > 1e-5:
        fail(f"{where}: timestamp {float(item['timestamp'])}, expected {k / fps}")
    # The detectors' environment state, when fowm recorded one.
    for key in ["observation.state", "action"] + [k for k in ["observation.environment_state"] if k in r]:
        if key not in item:
            fail(f"{where}: LeRobot returns no {key}")
        got = item[key].numpy()
        want = np.array(r[key], dtype=np.float32)
        if got.dtype != np.float32 or not np.array_equal(got, want):
            fail(f"{where}: {key} {got.tolist()} != {want.tolist()}")
    if np.float32(item["next.reward"].item()) != np.float32(r["next.reward"]):
        fail(f"{where}: next.reward {item['next.reward'].item()} != {r['next.reward']}")
    for key in ["next.done", "next.success"]:
        if bool(item[key].item()) != r[key]:
            fail(f"{where}: {key} {item[key].item()} != {r[key]}")
    for cam in cameras:
        t = item[cam]
        if tuple(t.shape) != (3, exp["image_size"], exp["image_size"]) or t.dtype != torch.float32:
            fail(f"{where}: {cam} has shape {tuple(t.shape)} dtype {t.dtype}")
        if pixels_hash(t) != r["images"][cam]:
            fail(f"{where}: {cam} pixels differ from what fowm wrote")


for i in range(len(ds)):
    compare(ds[i], i, f"row {i}")

# A delta_timestamps window with padding at both ends of an episode.
window = [k / fps for k in range(-2, 3)]
w = LeRobotDataset("local/fowm", root=root, video_backend="pyav", delta_timestamps={"action": window})
first = w[0]
if first["action_is_pad"].tolist() != [True, True, False, False, False]:
    fail(f"window at row 0 pads {first['action_is_pad'].tolist()}")
for e in episodes:
    last = e["from"] + e["length"] - 1
    item = w[last]
    pads = item["action_is_pad"].tolist()
    if pads != [False, False, False, True, True]:
        fail(f"window at the last row of episode {e['index']} pads {pads}")
    for j, off in enumerate(range(-2, 3)):
        src = min(max(last + off, e["from"]), last)
        if not np.array_equal(item["action"][j].numpy(), np.array(rows[src]["action"], dtype=np.float32)):
            fail(f"window row {last} offset {off} holds the wrong action")

# A DataLoader batch (catches None and ragged columns).
batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=4)))
if batch["observation.state"].shape[0] != min(4, len(ds)):
    fail(f"batch state shape {tuple(batch['observation.state'].shape)}")

# The episodes= filter.
last_e = episodes[-1]
f = LeRobotDataset("local/fowm", root=root, video_backend="pyav", episodes=[last_e["index"]])
if len(f) != last_e["length"]:
    fail(f"episodes=[{last_e['index']}] holds {len(f)} rows, expected {last_e['length']}")
compare(f[0], last_e["from"], "filtered row 0")

finish(json.dumps({"ok": True, "rows": len(ds), "episodes": ds.num_episodes, "lerobot": __import__("lerobot").__version__}))
