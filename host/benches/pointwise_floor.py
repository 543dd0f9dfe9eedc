#!/usr/bin/env python3
"""Throughput floors of the AVX2 pointwise inner loop on this CPU (x86-64 with AVX2, Linux, cc).

Times straight-line assembly that does one 16 -> 48 channel pixel of the int8 pointwise kernel
(`core/src/cnn/avx2.rs`) with no loop, memory or dependency overhead, and prints cycles per
pixel at the clock measured by a chain of dependent adds:

  reduction     8 broadcasts, 48 vpmaddwd (weights from memory), 42 vpaddd
  + requant     the narrow requantisation of the six vectors and the packs and stores
  f32 FMA       the same 768 multiply-adds as 96 FMAs on 8-lane f32 vectors, register-tiled
                16 outputs x 6 pixels as tract's kernels are

The int8 kernel cannot run a pixel faster than "+ requant"; the f32 line is the floor of an f32
GEMM's inner loop (before its packing and the rest). Run it on a quiet machine: the clock is
measured in the same process, and a busy core skews it. Usage: python3 host/benches/pointwise_floor.py
"""
import os
import subprocess
import sys
import tempfile


def reduction():
    body = []
    for k in range(8):
        body.append(f"vpbroadcastd {4 * k}(%%rsi), %%ymm15")
        for j in range(6):
            if k == 0:
                body.append(f"vpmaddwd {32 * j}(%%rdi), %%ymm15, %%ymm{j}")
            else:
                body.append(f"vpmaddwd {32 * (k * 6 + j)}(%%rdi), %%ymm15, %%ymm{6 + j}")
                body.append(f"vpaddd %%ymm{6 + j}, %%ymm{j}, %%ymm{j}")
    return body


def requant():
    body = []
    for j in range(6):
        # Rounding half up with the bias and the output zero point in the rounding term
        # (model format 3): multiply, add, shift.
        body += [
            f"vpmulld {2048 + 32 * j}(%%rdi), %%ymm{j}, %%ymm{j}",
            f"vpaddd {2304 + 32 * j}(%%rdi), %%ymm{j}, %%ymm{j}",
            f"vpsravd {2560 + 32 * j}(%%rdi), %%ymm{j}, %%ymm{j}",
        ]
    body += [
        "vpackssdw %%ymm1, %%ymm0, %%ymm0", "vpackssdw %%ymm3, %%ymm2, %%ymm2",
        # The clamp is the saturating packs' own (every exported layer's is the whole range).
        "vpacksswb %%ymm2, %%ymm0, %%ymm0", "vpermd %%ymm0, %%ymm14, %%ymm0",
        "vmovdqu %%ymm0, 0(%%rdx)",
        "vpackssdw %%ymm5, %%ymm4, %%ymm4", "vpacksswb %%ymm4, %%ymm4, %%ymm4",
        "vpermd %%ymm4, %%ymm14, %%ymm4", "vmovdqu %%xmm4, 32(%%rdx)",
        # The next pixel's staging: 16 input bytes sign-extended into pairs.
        "vpmovsxbw 0(%%rcx), %%ymm11", "vmovdqu %%ymm11, 64(%%rsi)",
    ]
    return body


def fma():
    # A register-tiled f32 microkernel of tract's kind: 16 outputs (two 8-lane vectors) x 6
    # pixels, 12 accumulators, per input channel two weight loads, six broadcasts and 12 FMAs.
    # 16 input channels; three such tiles make 48 outputs for 6 pixels, so a pixel is half a tile.
    body = []
    for k in range(16):
        body.append(f"vmovaps {64 * k}(%%rdi), %%ymm12")
        body.append(f"vmovaps {64 * k + 32}(%%rdi), %%ymm13")
        for p in range(6):
            body.append(f"vbroadcastss {4 * (16 * p + k)}(%%rsi), %%ymm14")
            body.append(f"vfmadd231ps %%ymm12, %%ymm14, %%ymm{2 * p}")
            body.append(f"vfmadd231ps %%ymm13, %%ymm14, %%ymm{2 * p + 1}")
    return body


def program(name, body, iters, per):
    asm = "\n".join(f'"{b}\\n\\t"' for b in body)
    clobber = ",".join(f'"xmm{i}"' for i in range(16))
    return f"""
#include <stdio.h>
#include <time.h>
static double now(void) {{ struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t);
  return t.tv_sec + t.tv_nsec * 1e-9; }}
int main(void) {{
  static int w[4096] __attribute__((aligned(64))); static int x[256] __attribute__((aligned(64)));
  static char o[256]; static char s[64];
  long n = 2000000000L, c = 0; double t0 = now();
  __asm__ volatile("1: add $1,%0; add $1,%0; add $1,%0; add $1,%0; dec %1; jnz 1b"
                   : "+r"(c), "+r"(n));
  double hz = 8e9 / (now() - t0);
  double best = 1e30;
  for (int r = 0; r < 5; r++) {{
    double t = now();
    for (long i = 0; i < {iters}L; i++) {{
      __asm__ volatile({asm} :: "D"(w), "S"(x), "d"(o), "c"(s) : "memory", {clobber});
    }}
    t = now() - t; if (t < best) best = t;
  }}
  printf("%-12s %6.1f cycles per pixel (16 -> 48 channels) at %.2f GHz\\n", "{name}",
         best * hz / {iters} * {per}, hz / 1e9);
  return 0;
}}
"""


def main():
    # (name, body, pixels-equivalents per pass: cycles per pass times this is per pixel)
    cases = [
        ("reduction", reduction(), 1.0),
        ("+ requant", reduction() + requant(), 1.0),
        ("f32 FMA", fma(), 0.5),
    ]
    with tempfile.TemporaryDirectory() as d:
        for name, body, per in cases:
            src = os.path.join(d, "floor.c")
            exe = os.path.join(d, "floor")
            with open(src, "w") as f:
                f.write(program(name, body, 5_000_000, per))
            subprocess.run(["cc", "-O2", "-o", exe, src], check=True)
            sys.stdout.flush()
            subprocess.run([exe], check=True)


if __name__ == "__main__":
    main()
