#!/usr/bin/env python3
"""Runs every command of evo_trajectories/evo_reference_output.txt twice in one run: through
evo's Python API (full precision) and through `ivslam eval --json`; prints a Markdown table and
fails if any statistic differs by more than 1e-6 relative.

Usage: evo_compare.py IVSLAM_BINARY DATA_DIR
"""
import json, subprocess, sys, tempfile, os

from evo.core import metrics, sync
from evo.tools import file_interface
from evo import main_ape, main_rpe

REL_TOL = 1e-6
STATS = ["rmse", "mean", "median", "std", "min", "max", "sse"]


def evo_stats(mode, ref, est, flags):
    if mode == "kitti":
        r = file_interface.read_kitti_poses_file(ref)
        e = file_interface.read_kitti_poses_file(est)
    else:
        r = (file_interface.read_euroc_csv_trajectory(ref) if mode == "euroc"
             else file_interface.read_tum_trajectory_file(ref))
        e = file_interface.read_tum_trajectory_file(est)
        r, e = sync.associate_trajectories(r, e, max_diff=0.01)
    if "--delta" in flags:
        d = float(flags[flags.index("--delta") + 1])
        unit = metrics.Unit.meters if flags[flags.index("--delta_unit") + 1] == "m" else metrics.Unit.frames
        rel = metrics.PoseRelation.rotation_angle_deg if "angle_deg" in flags else metrics.PoseRelation.translation_part
        res = main_rpe.rpe(r, e, rel, delta=d, delta_unit=unit)
    else:
        res = main_ape.ape(r, e, metrics.PoseRelation.translation_part,
                           align="-a" in flags or "-as" in flags, correct_scale="-as" in flags)
    return res.stats


def ivslam_stats(binary, mode, ref, est, flags):
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "m.json")
        cmd = [binary, "eval", "--gt", ref, "--est", est, "--json", out]
        cmd += ["--format", "kitti"] if mode == "kitti" else ["--format", "tum"]
        if mode == "euroc":
            cmd += ["--gt-format", "euroc"]
        if "--delta" in flags:
            cmd += ["--delta", flags[flags.index("--delta") + 1],
                    "--delta-unit", flags[flags.index("--delta_unit") + 1]]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        seg = json.load(open(out))["segments"][0]
    if "--delta" in flags:
        return seg["rpe_rot_deg"] if "angle_deg" in flags else seg["rpe_trans_m"]
    if "-as" in flags:
        return seg["ape_sim3_m"]
    if "-a" in flags:
        return seg["ape_se3_m"]
    return seg["ape_unaligned_m"]


def main():
    binary, data = sys.argv[1], sys.argv[2]
    cmds = [l[4:].split() for l in open(os.path.join(data, "evo_reference_output.txt")) if l.startswith("### ")]
    # Beyond the reference file: rotation over path-length pairs, Sim(3) on a stereo run.
    cmds += [
        ["evo_rpe", "kitti", "KITTI_00_gt.txt", "KITTI_00_ORB.txt", "--delta", "10", "--delta_unit", "m", "--pose_relation", "angle_deg"],
        ["evo_ape", "kitti", "KITTI_00_gt.txt", "KITTI_00_SPTAM.txt", "-as"],
        ["evo_rpe", "euroc", "V102_groundtruth.csv", "V102.txt", "--delta", "1", "--delta_unit", "m", "--pose_relation", "angle_deg"],
        ["evo_rpe", "tum", "fr2_desk_groundtruth.txt", "fr2_desk_ORB.txt", "--delta", "0.5", "--delta_unit", "m"],
    ]
    worst = 0.0
    print("| command | statistic | evo 1.38.1 | ivslam | relative difference |")
    print("|---|---|---|---|---|")
    for c in cmds:
        tool, mode, ref, est, flags = os.path.basename(c[0]), c[1], c[2], c[3], c[4:]
        ref, est = os.path.join(data, ref), os.path.join(data, est)
        ev = evo_stats(mode, ref, est, flags)
        iv = ivslam_stats(binary, mode, ref, est, flags)
        label = " ".join([tool, mode, os.path.basename(ref), os.path.basename(est)] + flags)
        for s in STATS:
            a, b = float(ev[s]), float(iv[s])
            rel = abs(a - b) / max(abs(a), 1e-300)
            worst = max(worst, rel)
            if s == "rmse" or rel > REL_TOL:
                print(f"| `{label}` | {s} | {a:.12g} | {b:.12g} | {rel:.2e} |")
    print(f"\nworst relative difference over {len(cmds)} commands x {len(STATS)} statistics: {worst:.3e}")
    if worst > REL_TOL:
        sys.exit(f"FAILED: worst relative difference {worst:.3e} > {REL_TOL}")


if __name__ == "__main__":
    main()
