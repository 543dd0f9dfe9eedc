#!/usr/bin/env python3
"""Trains a DBoW2 ORB vocabulary (ORB-SLAM's text format) from images.

ORB-SLAM3 needs a vocabulary; the usual 139 MB ORBvoc.txt cannot be fetched here, so we train
our own on images we are allowed to use (the synthetic world's training split, for example).
Hierarchical k-medians on 256-bit ORB descriptors (k-means++ seeding, bitwise-majority
centres, Hamming distance), as DBoW2 builds it; leaf weights are IDF = ln(N_images / n_i).

Text format read by ORB-SLAM's TemplatedVocabulary::loadFromTextFile:
  line 1: "k L scoring weighting"   (scoring 0 = L1-norm, weighting 0 = TF-IDF)
  then one line per node except the root, in id order:
  "parent_id is_leaf d0 … d31 weight"

usage: make_vocab.py --out voc.txt [--k 10] [--levels 5] [--per-image 1000] IMAGE_OR_DIR...
"""
import argparse
import pathlib
import sys

import cv2
import numpy as np

POPCOUNT = np.array([bin(i).count("1") for i in range(256)], dtype=np.uint16)


def hamming(a, b):
    """Pairwise Hamming distances between rows of a (N,32) and b (M,32) uint8 arrays."""
    return POPCOUNT[np.bitwise_xor(a[:, None, :], b[None, :, :])].sum(axis=2)


def majority(d):
    bits = np.unpackbits(d, axis=1)
    return np.packbits((bits.sum(axis=0) * 2 > len(d)).astype(np.uint8))


def kmedians(d, k, rng, iters=8):
    if len(d) <= k:
        return [d[i : i + 1] for i in range(len(d))], list(d)
    # k-means++ seeding
    centres = [d[rng.integers(len(d))]]
    dist = hamming(d, np.array(centres)).min(axis=1).astype(np.float64)
    for _ in range(1, k):
        p = dist**2
        s = p.sum()
        idx = rng.integers(len(d)) if s == 0 else rng.choice(len(d), p=p / s)
        centres.append(d[idx])
        dist = np.minimum(dist, hamming(d, d[idx : idx + 1])[:, 0])
    centres = np.array(centres)
    for _ in range(iters):
        assign = np.concatenate([hamming(d[i : i + 4096], centres).argmin(axis=1) for i in range(0, len(d), 4096)])
        new = np.array([majority(d[assign == j]) if np.any(assign == j) else centres[j] for j in range(k)])
        if np.array_equal(new, centres):
            break
        centres = new
    groups = [d[assign == j] for j in range(k)]
    return groups, list(centres)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("inputs", nargs="+")
    ap.add_argument("--out", required=True)
    ap.add_argument("--k", type=int, default=10)
    ap.add_argument("--levels", type=int, default=5)
    ap.add_argument("--per-image", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()

    files = []
    for inp in a.inputs:
        p = pathlib.Path(inp)
        files += sorted(x for x in p.rglob("*") if x.suffix.lower() in (".png", ".pgm", ".jpg", ".ppm")) if p.is_dir() else [p]
    if not files:
        sys.exit("error: no images found")
    orb = cv2.ORB_create(nfeatures=a.per_image, scaleFactor=1.2, nlevels=8, fastThreshold=20)
    per_image = []
    for f in files:
        img = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        if img is None:
            sys.exit(f"error: cannot read {f}")
        _, d = orb.detectAndCompute(img, None)
        if d is not None:
            per_image.append(d)
    all_d = np.concatenate(per_image)
    print(f"{len(files)} images, {len(all_d)} descriptors", file=sys.stderr)

    rng = np.random.default_rng(a.seed)
    nodes = [(-1, None, False)]  # (parent, descriptor, is_leaf); node 0 is the root
    words = []  # node ids of leaves
    stack = [(0, all_d, 0)]
    while stack:
        nid, d, level = stack.pop(0)
        groups, centres = kmedians(d, a.k, rng)
        for g, c in zip(groups, centres):
            cid = len(nodes)
            leaf = level + 1 >= a.levels or len(g) <= a.k
            nodes.append((nid, c, leaf))
            if leaf:
                words.append(cid)
            else:
                stack.append((cid, g, level + 1))

    # IDF weights: ln(N_images / images containing the word).
    children = {}
    for i in range(1, len(nodes)):
        children.setdefault(nodes[i][0], []).append(i)
    child_desc = {p: np.array([nodes[c][1] for c in cs]) for p, cs in children.items()}
    word_index = {nid: i for i, nid in enumerate(words)}
    contains = np.zeros(len(words), dtype=np.int64)
    for d in per_image:
        at = np.zeros(len(d), dtype=np.int64)  # current node of every descriptor
        for _ in range(a.levels):
            for p in np.unique(at):
                if p not in children:
                    continue
                sel = at == p
                best = hamming(d[sel], child_desc[p]).argmin(axis=1)
                at[sel] = np.array(children[p])[best]
        for w in np.unique(at):
            if int(w) in word_index:
                contains[word_index[int(w)]] += 1
    idf = np.log(len(per_image) / np.maximum(contains, 1))
    weight = {w: float(idf[i]) for i, w in enumerate(words)}

    with open(a.out, "w") as f:
        f.write(f"{a.k} {a.levels} 0 0\n")
        for nid in range(1, len(nodes)):
            parent, c, leaf = nodes[nid]
            f.write(f"{parent} {1 if leaf else 0} " + " ".join(str(int(x)) for x in c) + f" {weight.get(nid, 0.0):.6f}\n")
    print(f"wrote {a.out}: {len(nodes) - 1} nodes, {len(words)} words", file=sys.stderr)


if __name__ == "__main__":
    main()
