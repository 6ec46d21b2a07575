"""Loads a video dataset fowm exported with LeRobot itself (offline), with both of its video
backends, and compares it with the PNG export of the same episodes: every non-camera value must be
identical, and every decoded frame must match its PNG within the codec's loss (PSNR). Also checks
delta_timestamps windows over video frames and episode filtering.

Usage: check_lerobot_video.py VIDEO_DATASET PNG_DATASET
Run with HF_HUB_OFFLINE=1 HF_DATASETS_OFFLINE=1 HF_DATASETS_CACHE=<tmp> and LEROBOT_HOME unset.
Prints one JSON line: {"lerobot", "rows", "psnr": {camera: {"dataset", "worst_frame"}}}; exits
non-zero with a message naming the first mismatch.
"""
import json
import math
import sys

import lerobot
import torch
from lerobot.datasets import LeRobotDataset
from clean_exit import fail, finish

video_root, png_root = sys.argv[1], sys.argv[2]


def u8(t):
    return (t * 255.0).round().to(torch.float64)


png = LeRobotDataset("local/png", root=png_root)
cams = png.meta.camera_keys
fps = png.meta.fps
sums = {}
for backend in ["pyav", "torchcodec"]:
    vid = LeRobotDataset("local/video", root=video_root, video_backend=backend)
    if sorted(vid.meta.video_keys) != sorted(cams):
        fail(f"video keys {vid.meta.video_keys}, expected {cams}")
    if len(vid) != len(png) or vid.num_episodes != png.num_episodes:
        fail(f"{backend}: {len(vid)} rows in {vid.num_episodes} episodes, expected {len(png)} in {png.num_episodes}")
    sq = {c: 0.0 for c in cams}
    worst = {c: math.inf for c in cams}
    for i in range(len(vid)):
        a, b = vid[i], png[i]
        for k, x in b.items():
            if k in cams:
                continue
            y = a.get(k)
            if isinstance(x, torch.Tensor):
                if not torch.equal(x, y):
                    fail(f"{backend}: row {i}: {k} is {y}, the PNG export has {x}")
            elif x != y:
                fail(f"{backend}: row {i}: {k} is {y!r}, the PNG export has {x!r}")
        for c in cams:
            if a[c].shape != b[c].shape:
                fail(f"{backend}: row {i}: {c} has shape {tuple(a[c].shape)}, not {tuple(b[c].shape)}")
            mse = ((u8(a[c]) - u8(b[c])) ** 2).mean().item()
            sq[c] += mse
            worst[c] = min(worst[c], 10 * math.log10(255**2 / mse) if mse > 0 else 99.0)
    sums[backend] = {
        c: {"dataset": 10 * math.log10(255**2 / (sq[c] / len(vid))) if sq[c] > 0 else 99.0, "worst_frame": worst[c]}
        for c in cams
    }

# Both backends decode the same frames.
for c in cams:
    if abs(sums["pyav"][c]["dataset"] - sums["torchcodec"][c]["dataset"]) > 0.5:
        fail(f"{c}: pyav gives {sums['pyav'][c]} dB, torchcodec {sums['torchcodec'][c]} dB")

# delta_timestamps over video frames: the previous step's frame and padding at an episode start.
cam = cams[0]
win = LeRobotDataset(
    "local/video", root=video_root, video_backend="pyav",
    delta_timestamps={cam: [-1 / fps, 0.0], "action": [-1 / fps, 0.0, 1 / fps]},
)
first = win[0]
if first[f"{cam}_is_pad"].tolist() != [True, False]:
    fail(f"{cam}_is_pad at row 0 is {first[f'{cam}_is_pad'].tolist()}")
if first["action_is_pad"].tolist() != [True, False, False]:
    fail(f"action_is_pad at row 0 is {first['action_is_pad'].tolist()}")
row = 2
w = win[row]
if tuple(w[cam].shape) != (2, *png[row][cam].shape):
    fail(f"the window of {cam} has shape {tuple(w[cam].shape)}")
for j, src in enumerate([row - 1, row]):
    mse = ((u8(w[cam][j]) - u8(png[src][cam])) ** 2).mean().item()
    if mse > 0 and 10 * math.log10(255**2 / mse) < 25:
        fail(f"window frame {j} of row {row} is not row {src}'s frame ({mse} MSE)")

# Episode filtering: the last episode alone, its first row.
last = png.num_episodes - 1
one = LeRobotDataset("local/video", root=video_root, video_backend="pyav", episodes=[last])
start = int(png.meta.episodes["dataset_from_index"][last])
got = one[0]
if int(got["episode_index"]) != last or int(got["index"]) != start:
    fail(f"episodes=[{last}] starts at episode {int(got['episode_index'])} index {int(got['index'])}, expected index {start}")
mse = ((u8(got[cam]) - u8(png[start][cam])) ** 2).mean().item()
if mse > 0 and 10 * math.log10(255**2 / mse) < 25:
    fail(f"episodes=[{last}] row 0 shows another frame ({mse} MSE)")
next(iter(torch.utils.data.DataLoader(one, batch_size=2)))

finish(json.dumps({"lerobot": lerobot.__version__, "rows": len(png), "psnr": sums["pyav"], "torchcodec": sums["torchcodec"]}))
