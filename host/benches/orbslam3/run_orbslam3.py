#!/usr/bin/env python3
"""Runs ORB-SLAM3 (stereo, through the `pyorbslam3` wheel) on a KITTI-layout sequence.

Writes a TUM trajectory (one line per frame with a valid pose), a failures file (frame indices
where tracking was lost) and a JSON summary (frames, valid poses, failures, time per frame).
ORB-SLAM3 runs its own threads (local mapping, loop closing); time per frame is the wall time
of `track_stereo`, which is what a caller waits for.

usage: run_orbslam3.py --seq DIR --vocab VOC.txt --out DIR [--features 2000]
"""
import argparse
import json
import pathlib
import sys
import time

import cv2
import numpy as np
import pyorbslam3 as pos

# ORB-SLAM's classic settings format (rectified stereo: no distortion, Camera.bf = b·fx).
SETTINGS = """%YAML:1.0
Camera.type: "PinHole"
Camera.fx: {fx}
Camera.fy: {fy}
Camera.cx: {cx}
Camera.cy: {cy}
Camera.k1: 0.0
Camera.k2: 0.0
Camera.p1: 0.0
Camera.p2: 0.0
Camera.width: {w}
Camera.height: {h}
Camera.fps: {fps}
Camera.bf: {bf}
Camera.RGB: 1
ThDepth: 35.0
ORBextractor.nFeatures: {nf}
ORBextractor.scaleFactor: 1.2
ORBextractor.nLevels: 8
ORBextractor.iniThFAST: 20
ORBextractor.minThFAST: 7
Viewer.KeyFrameSize: 0.6
Viewer.KeyFrameLineWidth: 2.0
Viewer.GraphLineWidth: 1.0
Viewer.PointSize: 2.0
Viewer.CameraSize: 0.7
Viewer.CameraLineWidth: 3.0
Viewer.ViewpointX: 0.0
Viewer.ViewpointY: -100.0
Viewer.ViewpointZ: -0.1
Viewer.ViewpointF: 2000.0
"""


def read_calib(path):
    rows = {}
    for i, line in enumerate(open(path)):
        parts = line.replace(":", " ").split()
        if not parts:
            continue
        if parts[0][0].isalpha():
            rows[parts[0]] = [float(x) for x in parts[1:13]]
        else:
            rows[f"P{len(rows)}"] = [float(x) for x in parts[:12]]
    p0, p1 = rows["P0"], rows["P1"]
    fx, cx, fy, cy = p0[0], p0[2], p0[5], p0[6]
    return fx, fy, cx, cy, -p1[3] / p1[0]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seq", required=True)
    ap.add_argument("--vocab", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--features", type=int, default=2000)
    a = ap.parse_args()
    seq, out = pathlib.Path(a.seq), pathlib.Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    left_dir = next((seq / d for d in ("image_0", "image_l") if (seq / d).is_dir()), None)
    right_dir = next((seq / d for d in ("image_1", "image_r") if (seq / d).is_dir()), None)
    if left_dir is None or right_dir is None:
        sys.exit(f"error: {seq} has no image_0/image_1 or image_l/image_r")
    lefts = sorted(left_dir.glob("*.png")) + sorted(left_dir.glob("*.pgm"))
    rights = sorted(right_dir.glob("*.png")) + sorted(right_dir.glob("*.pgm"))
    if len(lefts) != len(rights) or not lefts:
        sys.exit(f"error: {len(lefts)} left and {len(rights)} right images")
    times = [float(l) for l in open(seq / "times.txt")] if (seq / "times.txt").exists() else [0.1 * i for i in range(len(lefts))]
    fx, fy, cx, cy, b = read_calib(seq / "calib.txt")
    h, w = cv2.imread(str(lefts[0]), cv2.IMREAD_GRAYSCALE).shape
    fps = max(1, round((len(times) - 1) / max(times[-1] - times[0], 1e-9)))
    settings = out / "orbslam3_settings.yaml"
    settings.write_text(SETTINGS.format(fx=fx, fy=fy, cx=cx, cy=cy, w=w, h=h, fps=fps, bf=b * fx, nf=a.features))

    failures, valid, per_frame = [], 0, []
    lost_before = False
    with open(out / "trajectory.tum", "w") as traj, pos.Slam(
        vocab_file=a.vocab, settings_file=str(settings), sensor=pos.Sensor.STEREO, use_viewer=False
    ) as slam:
        for i, (lf, rf, t) in enumerate(zip(lefts, rights, times)):
            left = cv2.imread(str(lf), cv2.IMREAD_GRAYSCALE)
            right = cv2.imread(str(rf), cv2.IMREAD_GRAYSCALE)
            t0 = time.perf_counter()
            r = slam.track_stereo(left, right, t)
            per_frame.append(time.perf_counter() - t0)
            lost = str(r.state).endswith("LOST")
            if lost and not lost_before:
                failures.append(i)
            lost_before = lost
            if r.pose_valid and r.pose_wc is not None:
                valid += 1
                m = np.asarray(r.pose_wc)
                q = rot_to_quat(m[:3, :3])
                traj.write(f"{t:.9f} {m[0,3]:.9f} {m[1,3]:.9f} {m[2,3]:.9f} {q[1]:.9f} {q[2]:.9f} {q[3]:.9f} {q[0]:.9f}\n")
    (out / "failures.csv").write_text("frame\n" + "".join(f"{f}\n" for f in failures))
    summary = {
        "frames": len(lefts),
        "valid_poses": valid,
        "failures": len(failures),
        "median_ms_per_frame": 1e3 * float(np.median(per_frame)),
        "mean_ms_per_frame": 1e3 * float(np.mean(per_frame)),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary))


def rot_to_quat(r):
    """Rotation matrix to (w, x, y, z), robust for every angle."""
    t = np.trace(r)
    if t > 0:
        s = 2.0 * np.sqrt(t + 1.0)
        return np.array([0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s])
    i = int(np.argmax(np.diag(r)))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = 2.0 * np.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
    q = np.empty(4)
    q[0] = (r[k, j] - r[j, k]) / s
    q[1 + i] = 0.25 * s
    q[1 + j] = (r[j, i] + r[i, j]) / s
    q[1 + k] = (r[k, i] + r[i, k]) / s
    return q


if __name__ == "__main__":
    main()
