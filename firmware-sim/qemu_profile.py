#!/usr/bin/env python3
"""Exact per-instruction profile of a firmware run from QEMU's own trace.

Record with QEMU logging every executed translation block (TB) in an address range, e.g. one
function's (addresses from `llvm-objdump -t ELF`):

    IVSLAM_QEMU_EXTRA="-d in_asm,exec,nochain -D qemu.log -dfilter 0xADDR+0xLEN" \\
        ./run.sh target/thumbv7em-none-eabihf/release/count_costmap

then `python3 qemu_profile.py qemu.log [N]` prints the instructions executed inside the range
and the N hottest TBs (executions × length, with their code). `nochain` makes QEMU log every
execution, so the counts are exact; the run is a few times slower while logging.
"""
import collections
import re
import sys


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    top = int(sys.argv[2]) if len(sys.argv) > 2 else 10
    tbs, execs, cur = {}, collections.Counter(), None
    with open(sys.argv[1], errors="replace") as f:
        for line in f:
            if line.startswith("IN:"):
                cur = []
                continue
            m = re.match(r"0x([0-9a-f]+):\s+(.*)", line)
            if m and cur is not None:
                cur.append((int(m.group(1), 16), m.group(2).strip()))
                continue
            if line.startswith("Trace"):
                m = re.search(r"\[[0-9a-f]+/([0-9a-f]+)/", line)
                if not m:
                    continue
                pc = int(m.group(1), 16)
                if cur:
                    tbs[pc], cur = cur, None
                execs[pc] += 1
    cost = sorted(((n * len(tbs.get(pc, [])), pc) for pc, n in execs.items()), reverse=True)
    total = sum(c for c, _ in cost)
    print(f"instructions executed in the range: {total}")
    for c, pc in cost[:top]:
        print(f"\nTB 0x{pc:x}: {c} instructions ({100 * c / max(total, 1):.1f} %), "
              f"{execs[pc]} executions of {len(tbs[pc])}")
        for a, t in tbs[pc]:
            print(f"  0x{a:x}: {t}")


if __name__ == "__main__":
    main()
