#!/usr/bin/env bash
# ORB-SLAM3 (stereo) and ivslam side by side on the same sequences, evaluated by `ivslam eval`.
#   host/benches/orbslam3/compare.sh [OUT_DIR]
# Needs: the data folder (IVSLAM_DATA, default ../shared/data), network access to PyPI for the
# venv, Debian's OpenGL/X11 runtime libraries (see README.md here). IVSLAM_BIN overrides the
# ivslam binary (default: built with --release).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../../.." && pwd)
out=${1:-$root/target/orbslam3-compare}
data=${IVSLAM_DATA:-$root/../shared/data}
mkdir -p "$out"
if [ -z "${IVSLAM_BIN:-}" ]; then
    (cd "$root" && cargo build --release -q -p ivslam-host)
    IVSLAM_BIN=$root/target/release/ivslam
fi
venv=$root/.venv
[ -x "$venv/bin/python" ] || python3 -m venv "$venv"
"$venv/bin/pip" install -q pyorbslam3 opencv-python-headless numpy
py=$venv/bin/python

# 1. A vocabulary trained on the synthetic world's TRAINING split only.
if [ ! -f "$out/voc.txt" ]; then
    for spec in "clean train 0" "clean train 2" "challenging train 4"; do
        set -- $spec
        "$IVSLAM_BIN" synth --suite "$1" --split "$2" --index "$3" --resolution kitti --frames 60 --out "$out/vocab-$1-$3" >/dev/null
    done
    "$py" "$here/make_vocab.py" --out "$out/voc.txt" --levels 5 "$out"/vocab-*/image_0
fi

# 2. Test sequences.
"$IVSLAM_BIN" synth --suite clean --split test --index 0 --resolution kitti --frames 150 --out "$out/synth-clean-test0" >/dev/null
"$IVSLAM_BIN" synth --suite challenging --split test --index 0 --resolution kitti --frames 150 --out "$out/synth-challenging-test0" >/dev/null

echo '| sequence | system | failures | trans. RPE (10 m) | ATE (SE3) | median time per frame |'
echo '|---|---|---|---|---|---|'
for seq in "$data/kitti_seq1" "$out/synth-clean-test0" "$out/synth-challenging-test0"; do
    name=$(basename "$seq")
    "$py" "$here/kitti_to_tum.py" "$seq" "$out/$name.gt.tum"
    "$py" "$here/run_orbslam3.py" --seq "$seq" --vocab "$out/voc.txt" --out "$out/$name.orbslam3" > "$out/$name.orbslam3.log" 2>&1
    "$IVSLAM_BIN" eval --gt "$out/$name.gt.tum" --est "$out/$name.orbslam3/trajectory.tum" --delta 10 \
        --json "$out/$name.orbslam3/metrics.json" > /dev/null
    "$IVSLAM_BIN" replay --dataset "kitti:$seq" --preset kitti --quiet --out "$out/$name.ivslam" > "$out/$name.ivslam.log" 2>&1
    # failures.csv (frame,t_ns,kind,detail) to the failure times in seconds that eval reads
    tail -n +2 "$out/$name.ivslam/failures.csv" | awk -F, '{ printf "%.9f\n", $2 / 1e9 }' > "$out/$name.ivslam/failure_times.txt"
    "$IVSLAM_BIN" eval --gt "$out/$name.gt.tum" --est "$out/$name.ivslam/trajectory.tum" --delta 10 \
        --failures "$out/$name.ivslam/failure_times.txt" --json "$out/$name.ivslam/metrics-eval.json" > /dev/null
    "$py" - "$out" "$name" <<'PY'
import csv, json, pathlib, statistics, sys
out, n = pathlib.Path(sys.argv[1]), sys.argv[2]
m = json.loads((out / f"{n}.ivslam/metrics-eval.json").read_text())
o = json.loads((out / f"{n}.orbslam3/metrics.json").read_text())
s = json.loads((out / f"{n}.orbslam3/summary.json").read_text())
rows = list(csv.DictReader(open(out / f"{n}.ivslam/frames.csv")))
t = statistics.median(float(r["total_ms"]) for r in rows)
print(f"| {n} | ivslam | {m['failures']} | {m['rpe_trans_pct']:.3f} % | {m['ape_se3_rmse_m']:.3f} m | {t:.1f} ms |")
print(f"| {n} | ORB-SLAM3 | {s['failures']} | {o['rpe_trans_pct']:.3f} % | {o['ape_se3_rmse_m']:.3f} m | {s['median_ms_per_frame']:.1f} ms |")
PY
done
