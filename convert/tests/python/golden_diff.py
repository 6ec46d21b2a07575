"""The golden reference: rewrites a fowm export with LeRobot's own writer (same frames, same
features, `LeRobotDataset.create` + `add_frame` + `save_episode` + `finalize`) and prints every
difference between the two datasets' layouts and values as JSON (an empty list means none).

Usage: golden_diff.py FOWM_DATASET SCRATCH_DIR
"""
import io
import json
import sys

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
from PIL import Image
from lerobot.datasets import LeRobotDataset
from clean_exit import finish

ours_root, golden_root = sys.argv[1], sys.argv[2]
DEFAULT = {"timestamp", "frame_index", "episode_index", "index", "task_index"}
info = json.load(open(f"{ours_root}/meta/info.json"))
features = {k: {**v, "shape": tuple(v["shape"])} for k, v in info["features"].items() if k not in DEFAULT}

ours = LeRobotDataset("local/ours", root=ours_root, video_backend="pyav")
golden = LeRobotDataset.create("local/golden", fps=info["fps"], features=features, root=golden_root,
                               robot_type=info["robot_type"], use_videos=False)
eps = ours.meta.episodes
for e in range(ours.num_episodes):
    for i in range(eps["dataset_from_index"][e], eps["dataset_to_index"][e]):
        it = ours[i]
        frame = {"task": it["task"]}
        for k, f in features.items():
            t = it[k]
            if f["dtype"] == "image":
                frame[k] = (t * 255).round().byte().permute(1, 2, 0).numpy()
            else:
                frame[k] = t.numpy().reshape(f["shape"])
        golden.add_frame(frame)
    golden.save_episode()
golden.finalize()

diffs = []


def norm(t):
    # Child field names (element/item) are not part of the type LeRobot casts to.
    return str(t).replace("<item: ", "<").replace("<element: ", "<")


ours_info = json.load(open(f"{ours_root}/meta/info.json"))
gold_info = json.load(open(f"{golden_root}/meta/info.json"))
for k in sorted(set(ours_info) | set(gold_info)):
    if k not in ours_info or k not in gold_info:
        diffs.append(f"info.json key {k}: only in {'golden' if k in gold_info else 'ours'}")
    elif ours_info[k] != gold_info[k]:
        diffs.append(f"info.json {k}: ours {ours_info[k]!r}, golden {gold_info[k]!r}")

for name, sub in [("data", "data/chunk-000/file-000.parquet"), ("episodes", "meta/episodes/chunk-000/file-000.parquet")]:
    a = {f.name: norm(f.type) for f in pq.read_schema(f"{ours_root}/{sub}")}
    b = {f.name: norm(f.type) for f in pq.read_schema(f"{golden_root}/{sub}")}
    for col in sorted(set(a) | set(b)):
        if a.get(col) != b.get(col):
            diffs.append(f"{name} column {col}: ours {a.get(col)}, golden {b.get(col)}")

ta = pq.read_table(f"{ours_root}/data").to_pandas()
tb = pq.read_table(f"{golden_root}/data").to_pandas()
for col in ta.columns:
    if col.startswith("observation.images."):
        same = all(np.array_equal(np.asarray(Image.open(io.BytesIO(x["bytes"]))), np.asarray(Image.open(io.BytesIO(y["bytes"]))))
                   for x, y in zip(ta[col], tb[col]))
    else:
        same = all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(ta[col], tb[col]))
    if not same or len(ta) != len(tb):
        diffs.append(f"data values of {col} differ")

sa = json.load(open(f"{ours_root}/meta/stats.json"))
sb = json.load(open(f"{golden_root}/meta/stats.json"))
for feat in sorted(set(sa) | set(sb)):
    if feat not in sa or feat not in sb:
        diffs.append(f"stats.json {feat}: only in {'golden' if feat in sb else 'ours'}")
        continue
    for stat in sorted(set(sa[feat]) | set(sb[feat])):
        if stat not in sa[feat] or stat not in sb[feat]:
            diffs.append(f"stats.json {feat}/{stat}: only in {'golden' if stat in sb[feat] else 'ours'}")
        elif np.shape(sa[feat][stat]) != np.shape(sb[feat][stat]):
            diffs.append(f"stats.json {feat}/{stat}: shape {np.shape(sa[feat][stat])} vs golden {np.shape(sb[feat][stat])}")
        elif stat in ("min", "max", "count") and not feat.startswith("observation.images.") and not np.allclose(sa[feat][stat], sb[feat][stat]):
            diffs.append(f"stats.json {feat}/{stat}: {sa[feat][stat]} vs golden {sb[feat][stat]}")

ka = pd.read_parquet(f"{ours_root}/meta/tasks.parquet")
kb = pd.read_parquet(f"{golden_root}/meta/tasks.parquet")
if not ka.equals(kb) or ka.index.name != kb.index.name:
    diffs.append(f"tasks differ: ours {ka.to_dict()} golden {kb.to_dict()}")

finish(json.dumps(diffs))
