#!/usr/bin/env python3
"""KITTI poses (+ optional times.txt, else 0.1 s steps) to a TUM trajectory.
usage: kitti_to_tum.py SEQ_DIR OUT.tum"""
import pathlib
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).parent))
from run_orbslam3 import rot_to_quat  # noqa: E402

seq, out = pathlib.Path(sys.argv[1]), sys.argv[2]
poses = [np.array([float(x) for x in l.split()]).reshape(3, 4) for l in open(seq / "poses.txt") if l.strip()]
times = [float(l) for l in open(seq / "times.txt")] if (seq / "times.txt").exists() else [0.1 * i for i in range(len(poses))]
with open(out, "w") as f:
    for t, m in zip(times, poses):
        q = rot_to_quat(m[:, :3])
        f.write(f"{t:.9f} {m[0,3]:.9f} {m[1,3]:.9f} {m[2,3]:.9f} {q[1]:.9f} {q[2]:.9f} {q[3]:.9f} {q[0]:.9f}\n")
