#!/usr/bin/env bash
# Builds the libFuzzer targets with sanitizer coverage (the flags `cargo fuzz build -s none`
# passes, on the pinned stable toolchain; no cargo-fuzz needed) and runs them for a while.
#
#   bash fuzz/run.sh [SECONDS] [TARGET] [-- LIBFUZZER_ARGS...]
#
# SECONDS (default 60) is per target; without TARGET every target in fuzz_targets/ runs in turn.
# The committed seeds (fuzz/seeds/TARGET) are read, never written: new inputs go to
# fuzz/target/corpus/TARGET, and an input that crashes is saved as
# fuzz/target/artifacts/TARGET/crash-* (replay it: fuzz/target/.../release/TARGET FILE).
# Exits non-zero when the fuzzer finds a crash.
set -euo pipefail
cd "$(dirname "$0")"
secs=60
target=
if [ $# -gt 0 ] && [ "$1" != "--" ]; then secs=$1; shift; fi
if [ $# -gt 0 ] && [ "$1" != "--" ]; then target=$1; shift; fi
if [ $# -gt 0 ] && [ "$1" = "--" ]; then shift; fi
if [ $# -gt 0 ] && [ "${1#-}" = "$1" ]; then
    echo "error: unexpected argument '$1' (usage: fuzz/run.sh [SECONDS] [TARGET] [-- LIBFUZZER_ARGS...])" >&2
    exit 2
fi
case "$secs" in ''|*[!0-9]*) echo "error: SECONDS must be a whole number, got '$secs'" >&2; exit 2;; esac
if [ -n "$target" ]; then
    [ -f "fuzz_targets/$target.rs" ] || { echo "error: no fuzz target '$target' (fuzz/fuzz_targets/)" >&2; exit 2; }
    targets=("$target")
else
    targets=()
    for f in fuzz_targets/*.rs; do targets+=("$(basename "$f" .rs)"); done
fi

triple=$(rustc -vV | sed -n 's/^host: //p')
flags="-Cpasses=sancov-module -Cllvm-args=-sanitizer-coverage-level=4"
flags+=" -Cllvm-args=-sanitizer-coverage-inline-8bit-counters -Cllvm-args=-sanitizer-coverage-pc-table"
flags+=" -Cllvm-args=-sanitizer-coverage-trace-compares -Cllvm-args=-sanitizer-coverage-stack-depth"
flags+=" -Cllvm-args=-simplifycfg-branch-fold-threshold=0 --cfg fuzzing"
# RUSTFLAGS replaces the workspace's per-target rustflags: keep the x86-64-v3 build, so the
# AVX2 kernels are the ones fuzzed against the reference.
case "$triple" in x86_64-*) flags+=" -Ctarget-cpu=x86-64-v3";; esac
RUSTFLAGS="$flags" cargo build --release --locked --target "$triple" --bins

for t in "${targets[@]}"; do
    bin="target/$triple/release/$t"
    corpus="target/corpus/$t"
    artifacts="target/artifacts/$t"
    mkdir -p "$corpus" "$artifacts"
    echo "fuzzing $t for ${secs}s (seeds: fuzz/seeds/$t, corpus: fuzz/$corpus)"
    "$bin" -max_total_time="$secs" -print_final_stats=1 -artifact_prefix="$artifacts/" \
        "$@" "$corpus" "seeds/$t"
done
