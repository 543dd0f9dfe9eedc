#!/usr/bin/env bash
# Bundle adjustment: ivslam's window BA (`ivslam ba`) against Ceres Solver on the same problem,
# one thread each, in the same run. Prints both solvers' initial/final cost (½Σρ), iterations,
# the median solve time of RUNS runs, the relative cost difference and the time ratio.
#
# usage: host/benches/ba_vs_ceres.sh [PROBLEM.txt] [MAX_ITER]
#   PROBLEM defaults to $IVSLAM_DATA/ba/problem_kf10_pts1000_seed1.txt
#   (IVSLAM_DATA defaults to ../shared/data beside the repository); MAX_ITER defaults to 100
#   (to convergence); RUNS (env, default 7) runs per solver; CERES_SOLVER (env) dense_schur or
#   sparse_schur (default dense_schur: the reduced camera system is dense, like ours).
# Needs g++ and libceres-dev (installed with apt-get when missing and running as root).
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
data="${IVSLAM_DATA:-$repo/../shared/data}"
problem="${1:-$data/ba/problem_kf10_pts1000_seed1.txt}"
max_iter="${2:-100}"
runs="${RUNS:-7}"
ceres_solver="${CERES_SOLVER:-dense_schur}"
[ -f "$problem" ] || { echo "error: problem file $problem not found (set IVSLAM_DATA)" >&2; exit 1; }

if ! [ -f /usr/include/ceres/ceres.h ]; then
  if [ "$(id -u)" = 0 ]; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libceres-dev g++ >/dev/null
  else
    echo "error: libceres-dev is not installed (sudo apt-get install libceres-dev g++)" >&2; exit 1
  fi
fi

out="$repo/target/ba-bench"
mkdir -p "$out"
echo "building ba_ceres (g++ -O2, Ceres $(dpkg-query -W -f='${Version}' libceres-dev 2>/dev/null || echo '?'))" >&2
g++ -O2 -std=c++17 -I/usr/include/eigen3 "$repo/host/benches/ceres/ba_ceres.cc" \
  -o "$out/ba_ceres" -lceres -lglog
echo "building ivslam (cargo --release)" >&2
(cd "$repo" && cargo build --release -q -p ivslam-host)
ivslam="$repo/target/release/ivslam"

# Alternate the solvers so machine load affects both alike.
: >"$out/ours_ms"; : >"$out/ceres_ms"
for i in $(seq "$runs"); do
  "$ivslam" ba "$problem" --max-iter "$max_iter" --json "$out/ours.json" >"$out/ours.txt"
  python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["solve_ms"])' "$out/ours.json" >>"$out/ours_ms"
  "$out/ba_ceres" "$problem" "$max_iter" "$ceres_solver" >"$out/ceres.txt"
  awk '$1=="solve_ms"{print $2}' "$out/ceres.txt" >>"$out/ceres_ms"
done

python3 - "$out" "$problem" "$runs" <<'PY'
import json, statistics, sys
out, problem, runs = sys.argv[1], sys.argv[2], int(sys.argv[3])
ours = json.load(open(f"{out}/ours.json"))
ceres = dict(l.split(None, 1) for l in open(f"{out}/ceres.txt").read().splitlines())
t_ours = statistics.median(float(x) for x in open(f"{out}/ours_ms"))
t_ceres = statistics.median(float(x) for x in open(f"{out}/ceres_ms"))
cf, co = float(ceres["final_cost"]), ours["final_cost"]
rel = abs(co - cf) / cf
ratio = t_ours / t_ceres
print(f"problem: {problem} ({ours['keyframes']} keyframes, {ours['points']} points, {ours['observations']} observations)")
print(f"{'':8} {'initial cost':>16} {'final cost':>16} {'iterations':>10} {'median solve':>13}")
print(f"{'ivslam':8} {ours['initial_cost']:16.6f} {co:16.6f} {ours['iterations']:10d} {t_ours:10.2f} ms")
print(f"{'ceres':8} {float(ceres['initial_cost']):16.6f} {cf:16.6f} {int(ceres['iterations']):10d} {t_ceres:10.2f} ms   ({ceres['linear_solver']}, {ceres['termination']})")
print(f"ceres time split (last run): jacobians {float(ceres['jacobian_ms']):.1f} ms, residuals {float(ceres['residual_ms']):.1f} ms, linear solver {float(ceres['linear_solver_ms']):.1f} ms")
print(f"final cost relative difference {rel:.3e}  (target ≤ 1e-6: {'PASS' if rel <= 1e-6 else 'FAIL'})")
print(f"time ratio ivslam/ceres {ratio:.3f}  (target ≤ 0.5: {'PASS' if ratio <= 0.5 else 'FAIL'}; median of {runs} runs each, one thread)")
PY
