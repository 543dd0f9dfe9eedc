#!/usr/bin/env bash
# Runs every check of the project, from a fresh machine:
#   formatting, clippy (warnings denied), all tests (incl. cross-architecture digests under QEMU),
#   the core built for thumbv7em-none-eabihf and aarch64-unknown-none, the Cortex-M7
#   firmware under QEMU against its golden output, and coverage-guided fuzzing of the model and
#   image parsers (fuzz/run.sh).
# It installs what a fresh machine lacks: the Rust targets (rustup) and, when run as root on
# Debian, QEMU and the AArch64 cross linker (apt). Otherwise it says what to install.
# Usage: bash tests/run-all.sh        (from anywhere; IVSLAM_DATA overrides ../shared/data)
set -euo pipefail
cd "$(dirname "$0")/.."
start=$(date +%s)
step() { printf '\n==> %s  (+%ss)\n' "$*" "$(( $(date +%s) - start ))"; }

step "toolchain and targets"
command -v rustup >/dev/null || { echo "error: rustup not found; install Rust from rustup.rs" >&2; exit 1; }
rustup show active-toolchain >/dev/null   # installs the pinned toolchain of rust-toolchain.toml
rustup component add rustfmt clippy >/dev/null
rustup target add thumbv7em-none-eabihf aarch64-unknown-none aarch64-unknown-linux-gnu >/dev/null

step "system packages (QEMU, AArch64 cross linker, C++ for libFuzzer)"
need=()
command -v qemu-system-arm >/dev/null || need+=(qemu-system-arm)
command -v qemu-aarch64 >/dev/null || need+=(qemu-user)
command -v aarch64-linux-gnu-gcc >/dev/null || need+=(gcc-aarch64-linux-gnu libc6-dev-arm64-cross)
command -v c++ >/dev/null || need+=(g++)   # libFuzzer, for the fuzz step
if [ ${#need[@]} -gt 0 ]; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        echo "installing: ${need[*]}"
        apt-get update -qq
        for p in "${need[@]}"; do
            DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "$p" >/dev/null
        done
    else
        echo "error: missing ${need[*]}; install them (Debian: sudo apt-get install ${need[*]})" >&2
        exit 1
    fi
fi

step "cargo fmt --check"
cargo fmt --all -- --check
cargo fmt --manifest-path firmware-sim/Cargo.toml -- --check
cargo fmt --manifest-path fuzz/Cargo.toml -- --check

step "cargo clippy -D warnings"
cargo clippy --workspace --all-targets --locked -- -D warnings
(cd firmware-sim && cargo clippy --release --locked -- -D warnings)
(cd fuzz && cargo clippy --locked -- -D warnings)

step "cargo doc -D warnings (no broken links in the API docs)"
RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --locked

step "core for bare-metal targets"
cargo build -p ivslam-core --release --locked --target thumbv7em-none-eabihf
cargo build -p ivslam-core --release --locked --target aarch64-unknown-none

step "build every test (one build, which the test steps below share)"
cargo test --workspace --locked --no-run

# The cross-architecture tests, picked by name out of that build. (`--test cross_arch` would
# resolve features without the other packages' dev-dependencies, and so rebuild tract and half
# its dependency tree a second time: about 3.5 minutes of a cold run.)
xarch=(x86_digests_match_golden cortex_m7_ firmware_ aarch64_matches_x86)
step "firmware under QEMU (Cortex-M7, mps2-an500) and AArch64 under qemu-user, against x86-64 and tests/golden/"
# They build the firmware (machine paths remapped, so its section sizes do not depend on where
# this checkout lives), run it in QEMU and compare with tests/golden/: the costmap, ORB and BA
# workloads (cross_arch.rs) and the Qvga tracker replaying a packed sequence (mcu_replay.rs).
cargo test --workspace --locked -q -- --nocapture "${xarch[@]}"

step "fuzz the model and image parsers (libFuzzer, 30 s + 10 s; fails on any crash)"
# Also replays the committed seeds, so a format change that breaks them fails here too.
bash fuzz/run.sh 30 model_blob
bash fuzz/run.sh 10 pgm

step "cargo test --workspace (all other tests)"
skip=()
for t in "${xarch[@]}"; do skip+=(--skip "$t"); done
cargo test --workspace --locked -- "${skip[@]}"

step "done in $(( $(date +%s) - start ))s"
