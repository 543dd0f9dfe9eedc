#!/usr/bin/env sh
# Boots a firmware ELF on QEMU's mps2-an500 (Cortex-M7) with semihosting.
#   run.sh FIRMWARE.elf [INPUT.pgm]
# The input path is handed to the firmware as its semihosting command line; relative paths are
# relative to the repository root (the script runs QEMU from there). Exit status is the
# firmware's (0 = success). QEMU is killed after IVSLAM_QEMU_TIMEOUT seconds (default 600).
set -eu
elf=$(cd "$(dirname "$1")" && pwd)/$(basename "$1")
input=${2:-tests/data/pattern_qvga.pgm}
root=$(cd "$(dirname "$0")/.." && pwd)
command -v qemu-system-arm >/dev/null 2>&1 || {
    echo "error: qemu-system-arm not found (Debian: apt-get install qemu-system-arm)" >&2
    exit 127
}
cd "$root"
exec timeout "${IVSLAM_QEMU_TIMEOUT:-600}" qemu-system-arm \
    -cpu cortex-m7 -machine mps2-an500 -nographic -monitor none -serial none \
    -semihosting-config enable=on,target=native,arg=ivslam-fw,arg="$input" \
    ${IVSLAM_QEMU_EXTRA:-} \
    -kernel "$elf"
