#!/usr/bin/env python3
"""ivslam's ORB extractor against OpenCV's ORB, in one run: quality and speed.

Quality, on the Oxford affine sets (graf, boat, bikes, leuven, wall; pairs 1->2 and 1->4) with
their ground-truth homographies, for both extractors with the same budget:
  * repeatability: keypoints of image 1 whose projection by H lands within EPS_PX of a keypoint
    of image N, over min(#kp1 visible in N, #kpN visible in 1);
  * matching score: mutual-nearest Hamming matches whose image-1 keypoint projects within EPS_PX
    of its match, over the same denominator.
Speed: median time of one extraction (pyramid + keypoints + descriptors) on a 640x480 image at
1000 features and a KITTI frame at 2000 features, one thread each (cv2.setNumThreads(1); our CLI
is single-threaded), in alternating rounds (ours, OpenCV, ours, ...) so that both sides see the
same machine (the shared VM's speed drifts by tens of percent within a minute); printed: each
side's best round, their ratio ours / OpenCV, and the median of the per-round ratios.

Both extractors read the same grey PNGs (converted once with OpenCV). OpenCV runs with
nfeatures = N, scaleFactor 1.2, nlevels 8, fastThreshold 20 (other settings default).

Usage (from the repository root):
    python3 host/benches/orb_vs_opencv.py [--data DIR] [--nfeatures 1000] [--repeat 30] [--rounds 5]
The script creates its own virtualenv under target/bench-venv and installs opencv-python-headless
and numpy there; it builds `ivslam` in release mode. Data: $IVSLAM_DATA or ../shared/data.
"""

import argparse
import os
import subprocess
import sys
import tempfile

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
VENV = os.path.join(ROOT, "target", "bench-venv")
EPS_PX = 3.0
SETS = ["graf", "boat", "bikes", "leuven", "wall"]
PAIRS = [2, 4]
EXTRA = os.environ.get("IVSLAM_ORB_ARGS", "").split()


def ensure_venv():
    py = os.path.join(VENV, "bin", "python")
    if os.path.realpath(sys.prefix) == os.path.realpath(VENV):
        return
    if not os.path.exists(py):
        print(f"creating {VENV} and installing opencv-python-headless, numpy", file=sys.stderr)
        subprocess.check_call([sys.executable, "-m", "venv", VENV])
        subprocess.check_call([py, "-m", "pip", "install", "-q", "opencv-python-headless", "numpy"])
    os.execv(py, [py] + sys.argv)


ensure_venv()

import cv2  # noqa: E402
import numpy as np  # noqa: E402


def data_dir(arg):
    if arg:
        return arg
    return os.environ.get("IVSLAM_DATA", os.path.join(ROOT, "..", "shared", "data"))


def build():
    subprocess.check_call(
        ["cargo", "build", "--release", "-q", "-p", "ivslam-host"], cwd=ROOT
    )
    return os.path.join(ROOT, "target", "release", "ivslam")


def ours(exe, png, n, repeat=1):
    """Runs `ivslam orb`; returns (xy, descriptors as uint8 [n,32], median ms)."""
    with tempfile.NamedTemporaryFile(suffix=".csv", delete=False) as f:
        csv = f.name
    out = subprocess.run(
        [exe, "orb", png, "--nfeatures", str(n), "--repeat", str(repeat), "--out", csv]
        + EXTRA,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    ms = None
    for line in out.splitlines():
        if line.startswith("median extraction time:"):
            ms = float(line.split(":")[1].split()[0])
    xy, desc = [], []
    with open(csv) as f:
        next(f)
        for line in f:
            p = line.strip().split(",")
            xy.append((float(p[0]), float(p[1])))
            desc.append(np.frombuffer(bytes.fromhex(p[5]), dtype=np.uint8))
    os.unlink(csv)
    xy = np.array(xy, dtype=np.float64).reshape(-1, 2)
    desc = np.array(desc, dtype=np.uint8).reshape(-1, 32)
    return xy, desc, ms


def opencv(gray, n):
    orb = cv2.ORB_create(nfeatures=n, scaleFactor=1.2, nlevels=8, fastThreshold=20)
    kps, desc = orb.detectAndCompute(gray, None)
    xy = np.array([k.pt for k in kps], dtype=np.float64).reshape(-1, 2)
    if desc is None:
        desc = np.zeros((0, 32), np.uint8)
    return xy, desc


def project(H, xy):
    p = np.hstack([xy, np.ones((len(xy), 1))]) @ H.T
    return p[:, :2] / p[:, 2:3]


def inside(xy, shape):
    h, w = shape[:2]
    return (xy[:, 0] >= 0) & (xy[:, 1] >= 0) & (xy[:, 0] <= w - 1) & (xy[:, 1] <= h - 1)


def hamming_matrix(a, b):
    x = np.unpackbits(a, axis=1).astype(np.uint16)
    y = np.unpackbits(b, axis=1).astype(np.uint16)
    return x @ (1 - y).T + (1 - x) @ y.T


def evaluate(xy1, d1, xy2, d2, H, shape1, shape2):
    """(repeatability, matching score, denominator)."""
    p12 = project(H, xy1)
    p21 = project(np.linalg.inv(H), xy2)
    v1 = inside(p12, shape2)
    v2 = inside(p21, shape1)
    denom = max(1, min(int(v1.sum()), int(v2.sum())))
    if len(xy1) == 0 or len(xy2) == 0:
        return 0.0, 0.0, denom
    # Repeatability: one-to-one within EPS (greedy by distance).
    a = p12[v1]
    b = xy2[v2]
    dist = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    pairs = np.argwhere(dist < EPS_PX)
    order = np.argsort(dist[pairs[:, 0], pairs[:, 1]], kind="stable")
    used_a, used_b, rep = set(), set(), 0
    for i, j in pairs[order]:
        if i not in used_a and j not in used_b:
            used_a.add(i)
            used_b.add(j)
            rep += 1
    # Matching score: mutual nearest neighbours by Hamming distance, then geometric check.
    hd = hamming_matrix(d1, d2)
    nn12 = hd.argmin(axis=1)
    nn21 = hd.argmin(axis=0)
    mutual = np.where(nn21[nn12] == np.arange(len(d1)))[0]
    err = np.linalg.norm(p12[mutual] - xy2[nn12[mutual]], axis=1)
    good = int(((err < EPS_PX) & v1[mutual]).sum())
    return rep / denom, good / denom, denom


def median_ms(f, repeat):
    import time

    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        ts.append((time.perf_counter() - t) * 1e3)
    return float(np.median(ts))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", help="data folder (default: $IVSLAM_DATA or ../shared/data)")
    ap.add_argument("--nfeatures", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=30, help="timing runs per image")
    ap.add_argument("--rounds", type=int, default=5, help="alternating timing rounds per image")
    ap.add_argument("--skip-speed", action="store_true")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    data = data_dir(args.data)
    exe = build()
    tmp = tempfile.mkdtemp(prefix="orb_vs_opencv_")
    n = args.nfeatures
    print(f"quality: nfeatures {n}, EPS {EPS_PX} px, OpenCV {cv2.__version__}")
    print(f"{'set':<8}{'pair':<6}{'kp ours':>8}{'kp cv':>7}{'rep ours':>10}{'rep cv':>8}{'MS ours':>9}{'MS cv':>7}")
    tot = np.zeros(4)
    rows = 0
    for s in SETS:
        folder = os.path.join(data, "oxford_affine", s)
        imgs = {}
        for k in [1] + PAIRS:
            g = cv2.imread(os.path.join(folder, f"img{k}.png"), cv2.IMREAD_GRAYSCALE)
            if g is None:
                sys.exit(f"cannot read {folder}/img{k}.png")
            png = os.path.join(tmp, f"{s}{k}.png")
            cv2.imwrite(png, g)
            o_xy, o_d, _ = ours(exe, png, n)
            c_xy, c_d = opencv(g, n)
            imgs[k] = (g, o_xy, o_d, c_xy, c_d)
        for k in PAIRS:
            H = np.loadtxt(os.path.join(folder, f"H1to{k}p"))
            g1, o1, od1, c1, cd1 = imgs[1]
            gk, ok, odk, ck, cdk = imgs[k]
            ro, mo, _ = evaluate(o1, od1, ok, odk, H, g1.shape, gk.shape)
            rc, mc, _ = evaluate(c1, cd1, ck, cdk, H, g1.shape, gk.shape)
            print(f"{s:<8}{'1->' + str(k):<6}{len(o1):>8}{len(c1):>7}{ro:>10.3f}{rc:>8.3f}{mo:>9.3f}{mc:>7.3f}")
            tot += [ro, rc, mo, mc]
            rows += 1
    m = tot / rows
    print(f"{'mean':<14}{'':>15}{m[0]:>10.3f}{m[1]:>8.3f}{m[2]:>9.3f}{m[3]:>7.3f}")
    print(f"matching score ours/OpenCV: {m[2] / m[3]:.3f}   repeatability ours/OpenCV: {m[0] / m[1]:.3f}")
    if args.skip_speed:
        return
    print(
        f"\nspeed: median of {args.repeat} runs, one thread each, in {args.rounds} alternating rounds "
        "(ours, OpenCV, ours, ...); best round per side, and the median of the per-round ratios"
    )
    graf = cv2.imread(os.path.join(data, "oxford_affine", "graf", "img1.png"), cv2.IMREAD_GRAYSCALE)
    vga = np.ascontiguousarray(graf[80:560, 80:720])
    vga_png = os.path.join(tmp, "graf_640x480.png")
    cv2.imwrite(vga_png, vga)
    kitti_png = os.path.join(data, "kitti_seq1", "image_l", "000000.png")
    kitti = cv2.imread(kitti_png, cv2.IMREAD_GRAYSCALE)
    print(f"{'image':<26}{'features':>9}{'ours ms':>9}{'OpenCV ms':>11}{'ratio':>7}{'per-round ratio':>17}")
    for name, png, g, nf in [
        ("graf crop 640x480", vga_png, vga, 1000),
        (f"KITTI {kitti.shape[1]}x{kitti.shape[0]}", kitti_png, kitti, 2000),
    ]:
        orb = cv2.ORB_create(nfeatures=nf, scaleFactor=1.2, nlevels=8, fastThreshold=20)
        orb.detectAndCompute(g, None)
        t_ours, t_cv = [], []
        for _ in range(args.rounds):
            t_ours.append(ours(exe, png, nf, args.repeat)[2])
            t_cv.append(median_ms(lambda: orb.detectAndCompute(g, None), args.repeat))
        per_round = float(np.median([a / b for a, b in zip(t_ours, t_cv)]))
        o, c = min(t_ours), min(t_cv)
        print(f"{name:<26}{nf:>9}{o:>9.2f}{c:>11.2f}{o / c:>7.2f}{per_round:>17.2f}")

if __name__ == "__main__":
    main()
