"""Writes a small LeRobot v3.0 dataset with video features using LeRobot's own writer (PyAV,
SVT-AV1, its default settings), for fowm's video import tests: a dataset as people publish them.

Usage: make_lerobot_video_dataset.py ROOT
The frames are smooth colour gradients with a moving square, so that codec loss is small and a
frame shown at the wrong time is easy to tell apart.
"""
import sys

import numpy as np
from lerobot.datasets import LeRobotDataset
from clean_exit import finish

root = sys.argv[1]
H, W = 96, 96
features = {
    "observation.state": {"dtype": "float32", "shape": (6,), "names": ["j0", "j1", "j2", "j3", "j4", "grip"]},
    "action": {"dtype": "float32", "shape": (3,), "names": ["vx", "vy", "grip"]},
    "next.reward": {"dtype": "float32", "shape": (1,), "names": None},
    "next.done": {"dtype": "bool", "shape": (1,), "names": None},
    "next.success": {"dtype": "bool", "shape": (1,), "names": None},
    "observation.images.wrist": {"dtype": "video", "shape": (H, W, 3), "names": ["height", "width", "channels"]},
}
ds = LeRobotDataset.create("local/other_tool", fps=10, features=features, root=root, robot_type="so101_follower", use_videos=True)
rng = np.random.default_rng(7)
yy, xx = np.mgrid[0:H, 0:W]
n = 0
for e, (length, task) in enumerate([(6, "pick the cube"), (9, "push the cube"), (4, "pick the cube")]):
    for k in range(length):
        img = np.stack([(xx * 2 + n * 9) % 256, (yy * 3 + e * 60) % 256, np.full((H, W), 40 + 10 * k)], axis=-1)
        x0 = 5 + 6 * k
        img[20:36, x0:x0 + 16] = [240, 240, 30]
        ds.add_frame({
            "observation.state": rng.normal(size=6).astype(np.float32),
            "action": rng.uniform(-1, 1, size=3).astype(np.float32),
            "next.reward": np.array([float(k == length - 1)], dtype=np.float32),
            "next.done": np.array([k == length - 1]),
            "next.success": np.array([k == length - 1 and e != 1]),
            "observation.images.wrist": img.astype(np.uint8),
            "task": task,
        })
        n += 1
    ds.save_episode()
ds.finalize()
finish("ok")
