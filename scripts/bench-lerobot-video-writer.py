#!/usr/bin/env python3
"""The baseline of `fowm convert bench --video`: LeRobot 0.6's own writer encoding the same frames
as video features, and the quality (PSNR) of every video dataset in the comparison, measured one
way for all of them.

The frames come from fowm's PNG export of the recorded episodes (84x84 after fowm's area resize),
decoded into memory before the clock starts, so LeRobot is timed on its writing alone:
`LeRobotDataset.create(use_videos=True)`, `add_frame` for every row, `save_episode` per episode
(where LeRobot encodes the episode's video with PyAV and SVT-AV1) and `finalize`.

PSNR: every frame of a video dataset, decoded with PyAV, against the same PNG frame; the mean
squared error over all frames and cameras gives one figure per dataset.

Usage: bench-lerobot-video-writer.py --png DIR --out DIR [--measure DIR ...]
Prints one JSON line: {"frames", "seconds", "bytes", "psnr", "measured": {DIR: {"bytes", "psnr"}}}.
"""
import argparse
import glob
import io
import json
import math
import os
import time

import av
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
from PIL import Image

ap = argparse.ArgumentParser()
ap.add_argument("--png", required=True)
ap.add_argument("--out", required=True)
ap.add_argument("--measure", action="append", default=[])
args = ap.parse_args()

info = json.load(open(os.path.join(args.png, "meta/info.json")))
fps = info["fps"]
cams = [k for k, f in info["features"].items() if f["dtype"] == "image"]
numeric = [k for k, f in info["features"].items() if f["dtype"] not in ("image", "video") and k not in
           ("timestamp", "frame_index", "episode_index", "index", "task_index")]
table = pq.read_table(sorted(glob.glob(os.path.join(args.png, "data/*/*.parquet"))))
rows = table.to_pylist()
frames = {c: [np.array(Image.open(io.BytesIO(r[c]["bytes"])).convert("RGB")) for r in rows] for c in cams}
tasks_table = pd.read_parquet(os.path.join(args.png, "meta/tasks.parquet"))
tasks = {int(i): name for name, i in zip(tasks_table.index, tasks_table["task_index"])}


def video_bytes(root):
    return sum(os.path.getsize(p) for p in glob.glob(os.path.join(root, "videos/**/*.mp4"), recursive=True))


def decoded(mp4):
    with av.open(mp4) as c:
        return [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]


def psnr(root):
    """Dataset PSNR of the video dataset at `root` against the PNG frames, row by row."""
    eps = pd.concat([pd.read_parquet(p) for p in sorted(glob.glob(os.path.join(root, "meta/episodes/*/*.parquet")))])
    sq, n = 0.0, 0
    for c in cams:
        cache = {}
        for _, e in eps.iterrows():
            mp4 = os.path.join(root, f"videos/{c}/chunk-{int(e[f'videos/{c}/chunk_index']):03d}/file-{int(e[f'videos/{c}/file_index']):03d}.mp4")
            if mp4 not in cache:
                cache[mp4] = decoded(mp4)
            first = round(float(e[f"videos/{c}/from_timestamp"]) * fps)
            start = int(e["dataset_from_index"])
            for k in range(int(e["length"])):
                a = cache[mp4][first + k].astype(np.float64)
                b = frames[c][start + k].astype(np.float64)
                sq += ((a - b) ** 2).mean()
                n += 1
    return 10 * math.log10(255 ** 2 / (sq / n))


from lerobot.datasets import LeRobotDataset  # noqa: E402  (after the frames are in memory)

features = {k: {"dtype": info["features"][k]["dtype"], "shape": tuple(info["features"][k]["shape"]), "names": info["features"][k]["names"]} for k in numeric}
for c in cams:
    features[c] = {"dtype": "video", "shape": tuple(info["features"][c]["shape"]), "names": ["height", "width", "channels"]}

start = time.perf_counter()
ds = LeRobotDataset.create("local/bench", fps=fps, features=features, root=args.out, use_videos=True)
episode = rows[0]["episode_index"]
for i, r in enumerate(rows):
    if r["episode_index"] != episode:
        ds.save_episode()
        episode = r["episode_index"]
    frame = {k: np.asarray(r[k], dtype=np.float32 if features[k]["dtype"] == "float32" else None).reshape(features[k]["shape"]) for k in numeric}
    for k in numeric:
        if features[k]["dtype"] == "bool":
            frame[k] = np.asarray([r[k]], dtype=bool)
    for c in cams:
        frame[c] = frames[c][i]
    frame["task"] = tasks[r["task_index"]]
    ds.add_frame(frame)
ds.save_episode()
ds.finalize()
seconds = time.perf_counter() - start

print(json.dumps({
    "frames": len(rows),
    "seconds": seconds,
    "bytes": video_bytes(args.out),
    "psnr": psnr(args.out),
    "measured": {d: {"bytes": video_bytes(d), "psnr": psnr(d)} for d in args.measure},
}))
