"""Writes a small LeRobot v3.0 dataset with LeRobot's own writer (image features, no video), for
fowm's import tests: data recorded with another tool.

Usage: make_lerobot_dataset.py ROOT
"""
import sys

import numpy as np
from lerobot.datasets import LeRobotDataset
from clean_exit import finish

root = sys.argv[1]
features = {
    "observation.state": {"dtype": "float32", "shape": (6,), "names": ["j0", "j1", "j2", "j3", "j4", "grip"]},
    "action": {"dtype": "float32", "shape": (3,), "names": ["vx", "vy", "grip"]},
    "next.reward": {"dtype": "float32", "shape": (1,), "names": None},
    "next.done": {"dtype": "bool", "shape": (1,), "names": None},
    "next.success": {"dtype": "bool", "shape": (1,), "names": None},
    "observation.images.wrist": {"dtype": "image", "shape": (32, 32, 3), "names": ["height", "width", "channels"]},
}
ds = LeRobotDataset.create("local/other_tool", fps=10, features=features, root=root, robot_type="so101_follower", use_videos=False)
rng = np.random.default_rng(7)
for e, (length, task) in enumerate([(6, "pick the cube"), (9, "push the cube"), (4, "pick the cube")]):
    for k in range(length):
        ds.add_frame({
            "observation.state": rng.normal(size=6).astype(np.float32),
            "action": rng.uniform(-1, 1, size=3).astype(np.float32),
            "next.reward": np.array([float(k == length - 1)], dtype=np.float32),
            "next.done": np.array([k == length - 1]),
            "next.success": np.array([k == length - 1 and e != 1]),
            "observation.images.wrist": rng.integers(0, 256, size=(32, 32, 3), dtype=np.uint8),
            "task": task,
        })
    ds.save_episode()
ds.finalize()
finish("ok")
