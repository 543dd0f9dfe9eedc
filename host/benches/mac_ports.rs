//! Throughput of the multiply instructions the costmap kernels and tract rely on, on this CPU:
//! `vpmaddwd` (the int8 kernels' 16 multiply-accumulates: 8 lanes × an `i16` pair), `vpmuludq`
//! (their requantisation) and `vfmadd231ps` (tract's f32 kernels: 8 multiply-accumulates), each
//! as twelve independent chains so latency does not limit it, and `vpmaddwd` + `vpmuludq`
//! interleaved (whether they share an execution port). Prints nanoseconds per instruction and
//! multiply-accumulates per nanosecond; no criterion (a few seconds).
//! Run: `cargo bench -p ivslam-host --bench mac_ports`.

#[cfg(all(
    target_arch = "x86_64",
    target_feature = "avx2",
    target_feature = "fma"
))]
fn main() {
    use safe_arch::*;
    use std::hint::black_box;
    use std::time::Instant;

    const CHAINS: usize = 12;
    const ROUNDS: usize = 8_000_000;
    /// Best of five timings of `f`, in ns per instruction (`CHAINS · ROUNDS` of them).
    fn time(mut f: impl FnMut()) -> f64 {
        (0..5)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64() * 1e9 / (CHAINS * ROUNDS) as f64
            })
            .fold(f64::INFINITY, f64::min)
    }
    let b = black_box(set_splat_i32_m256i(0x0003_0001));
    let g = black_box(set_splat_m256(1.0));
    let h = black_box(set_splat_m256(0.0));
    let madd = time(|| {
        let mut a = [set_splat_i32_m256i(1); CHAINS];
        for _ in 0..ROUNDS {
            for v in a.iter_mut() {
                *v = mul_i16_horizontal_add_m256i(*v, b);
            }
        }
        black_box(a);
    });
    let muludq = time(|| {
        let mut a = [set_splat_i32_m256i(1); CHAINS];
        for _ in 0..ROUNDS {
            for v in a.iter_mut() {
                *v = mul_u64_low_bits_m256i(*v, b);
            }
        }
        black_box(a);
    });
    let fma = time(|| {
        let mut a = [set_splat_m256(1.0); CHAINS];
        for _ in 0..ROUNDS {
            for v in a.iter_mut() {
                *v = fused_mul_add_m256(*v, g, h);
            }
        }
        black_box(a);
    });
    let mixed = time(|| {
        let mut a = [set_splat_i32_m256i(1); CHAINS];
        for _ in 0..ROUNDS {
            for (i, v) in a.iter_mut().enumerate() {
                *v = if i % 2 == 0 {
                    mul_i16_horizontal_add_m256i(*v, b)
                } else {
                    mul_u64_low_bits_m256i(*v, b)
                };
            }
        }
        black_box(a);
    });
    println!("ns per instruction, {CHAINS} independent chains, best of 5:");
    println!(
        "  vpmaddwd             {madd:.3}   ({:.1} int16 MACs/ns)",
        16.0 / madd
    );
    println!("  vpmuludq             {muludq:.3}");
    println!("  vpmaddwd + vpmuludq  {mixed:.3}   (interleaved; ≈ either alone: one port)");
    println!(
        "  vfmadd231ps          {fma:.3}   ({:.1} f32 MACs/ns)",
        8.0 / fma
    );
    println!(
        "peak MAC rate int8 (vpmaddwd) / f32 (FMA): {:.2}",
        (16.0 / madd) / (8.0 / fma)
    );
}

#[cfg(not(all(
    target_arch = "x86_64",
    target_feature = "avx2",
    target_feature = "fma"
)))]
fn main() {
    println!("mac_ports: x86-64 with AVX2 and FMA only (this build has neither); nothing measured");
}
