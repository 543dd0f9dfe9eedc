#!/usr/bin/env bash
# Compares `ivslam eval` with evo 1.38.1 in the same run, statistic by statistic, at full
# precision (≤ 1e-6 relative). Creates its own venv (target/evo-venv) and installs evo there.
# Usage: tests/scripts/evo_compare.sh   (data from $IVSLAM_DATA or ../shared/data)
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
data="${IVSLAM_DATA:-$root/../shared/data}/evo_trajectories"
if [ ! -f "$data/evo_reference_output.txt" ]; then
  echo "error: $data/evo_reference_output.txt not found (set IVSLAM_DATA to the folder holding evo_trajectories/)" >&2
  exit 1
fi
venv="$root/target/evo-venv"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q evo==1.38.1 numpy==2.4.6 scipy==1.17.1
fi
cargo build -q --release -p ivslam-host --bin ivslam
"$venv/bin/python" "$root/tests/scripts/evo_compare.py" "$root/target/release/ivslam" "$data"
