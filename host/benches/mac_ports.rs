//! Throughput of the multiply instructions the costmap kernels and tract rely on, on this CPU:
//! `vpmaddwd` (the int8 kernels' 16 multiply-accumulates: 8 lanes × an `i16` pair), `vpmuludq`
//! (their requantisation) and `vfmadd231ps` (tract's f32 kernels: 8 multiply-accumulates), each
//! as twelve independent chains so latency does not limit it, and `vpmaddwd` + `vpmuludq`
//! interleaved (whether they share an execution port); then the int8 kernels' step (`vpmaddwd`
//! on an input read from memory, its product added into one of twelve accumulators), and
//! `vpmaddwd` and FMAs mixed in one loop, as a hybrid kernel (some outputs in `i16` pairs, the others in exact `f32`) would
//! issue them; then `vpmaddubsw` (32 `u8 × i8` products summed in saturating `i16` pairs), alone,
//! interleaved with `vpmaddwd`, and as the step a kernel on it would take (`vpmaddubsw`, then its
//! pairs widened to `i32` by `vpmaddwd` against ones or by shifts, then added). Prints nanoseconds per instruction and multiply-accumulates per nanosecond; no
//! criterion (a few seconds).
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
    /// Twelve chains of `op(chain index, value, b)` on `i32` vectors, in ns per instruction.
    fn chains(b: m256i, op: impl Fn(usize, m256i, m256i) -> m256i) -> f64 {
        time(|| {
            let mut a = [set_splat_i32_m256i(1); CHAINS];
            for _ in 0..ROUNDS {
                for (i, v) in a.iter_mut().enumerate() {
                    *v = op(i, *v, b);
                }
            }
            black_box(a);
        })
    }
    let b = black_box(set_splat_i32_m256i(0x0003_0001));
    let g = black_box(set_splat_m256(1.0));
    let h = black_box(set_splat_m256(0.0));
    let madd = chains(b, |_, v, b| mul_i16_horizontal_add_m256i(v, b));
    let muludq = chains(b, |_, v, b| mul_u64_low_bits_m256i(v, b));
    let fma = time(|| {
        let mut a = [set_splat_m256(1.0); CHAINS];
        for _ in 0..ROUNDS {
            for v in a.iter_mut() {
                *v = fused_mul_add_m256(*v, g, h);
            }
        }
        black_box(a);
    });
    let mixed = chains(b, |i, v, b| {
        if i % 2 == 0 {
            mul_i16_horizontal_add_m256i(v, b)
        } else {
            mul_u64_low_bits_m256i(v, b)
        }
    });
    /// `NI` chains of `vpmaddwd` (with `ACC`, each product added into its chain by `vpaddd`, as
    /// the kernels accumulate) and `NF` chains of `vfmadd231ps`, one step of each per round;
    /// multiply-accumulates per ns, best of five.
    fn mix<const NI: usize, const NF: usize, const ACC: bool>(b: m256i, g: m256) -> f64 {
        let rounds = ROUNDS * CHAINS / NI.max(NF);
        // With `ACC`, each product's input is read from memory (as the kernels' pair rows and
        // broadcasts are), so only the `vpaddd` chains through the accumulator: a product fed by
        // its own accumulator would make `vpmaddwd`'s latency, not its ports, the limit.
        let xs = [set_splat_i32_m256i(0x0002_0001); 12];
        let ns_per_unit = time(|| {
            let mut a = [set_splat_i32_m256i(1); NI];
            let mut f = [set_splat_m256(1.0); NF];
            for _ in 0..rounds {
                let xs = black_box(&xs);
                for (i, v) in a.iter_mut().enumerate() {
                    let p = if ACC {
                        mul_i16_horizontal_add_m256i(xs[i % 12], b)
                    } else {
                        mul_i16_horizontal_add_m256i(*v, b)
                    };
                    *v = if ACC { add_i32_m256i(*v, p) } else { p };
                }
                for v in f.iter_mut() {
                    *v = fused_mul_add_m256(*v, g, g);
                }
            }
            black_box((a, f));
        });
        (rounds * (16 * NI + 8 * NF)) as f64 / (ns_per_unit * (CHAINS * ROUNDS) as f64)
    }
    let maddubs = chains(b, |_, v, b| mul_u8i8_add_horizontal_saturating_m256i(v, b));
    let maddubs_wd = chains(b, |i, v, b| {
        if i % 2 == 0 {
            mul_u8i8_add_horizontal_saturating_m256i(v, b)
        } else {
            mul_i16_horizontal_add_m256i(v, b)
        }
    });
    let ones = black_box(set_splat_i16_m256i(1));
    /// Six accumulators, each fed by an independent `vpmaddubsw` whose `i16` pair sums `widen`
    /// adds into it as `i32`; multiply-accumulates per ns.
    fn u8_step(b: m256i, widen: impl Fn(m256i, m256i) -> m256i) -> f64 {
        let rounds = ROUNDS * CHAINS / 6;
        let ns = time(|| {
            let mut x = [set_splat_i32_m256i(1); 6];
            let mut acc = [set_splat_i32_m256i(0); 6];
            for _ in 0..rounds {
                for (x, acc) in x.iter_mut().zip(acc.iter_mut()) {
                    *x = mul_u8i8_add_horizontal_saturating_m256i(*x, b);
                    *acc = widen(*acc, *x);
                }
            }
            black_box((x, acc));
        });
        (rounds * 6 * 32) as f64 / (ns * (CHAINS * ROUNDS) as f64)
    }
    // Widening by `vpmaddwd` against ones (the multiply port again), or by shifts: the low
    // `i16` of each lane sign-extended (`vpslld`, `vpsrad`) plus the high one (`vpsrad`).
    let u8_madd = u8_step(b, |acc, x| {
        add_i32_m256i(acc, mul_i16_horizontal_add_m256i(x, ones))
    });
    let u8_shift = u8_step(b, |acc, x| {
        let lo = shr_imm_i32_m256i::<16>(shl_imm_u32_m256i::<16>(x));
        add_i32_m256i(add_i32_m256i(acc, lo), shr_imm_i32_m256i::<16>(x))
    });
    /// What an interleaved loop's time per instruction says of two instructions' ports.
    fn ports(mixed: f64, x: f64, y: f64) -> &'static str {
        if mixed > 0.8 * x.max(y) {
            "≈ either alone: they share their ports"
        } else {
            "faster than either alone: they issue on different ports"
        }
    }
    let peak_i = mix::<6, 0, false>(b, g);
    let kern_i = mix::<12, 0, true>(b, g);
    let co = mix::<6, 6, false>(b, g);
    let hy11 = mix::<6, 6, true>(b, g);
    let hy64 = mix::<6, 4, true>(b, g);
    let hy61 = mix::<6, 1, true>(b, g);
    println!("ns per instruction, {CHAINS} independent chains, best of 5:");
    println!(
        "  vpmaddwd             {madd:.3}   ({:.1} int16 MACs/ns)",
        16.0 / madd
    );
    println!("  vpmuludq             {muludq:.3}");
    println!(
        "  vpmaddwd + vpmuludq  {mixed:.3}   (interleaved; {})",
        ports(mixed, madd, muludq)
    );
    println!(
        "  vfmadd231ps          {fma:.3}   ({:.1} f32 MACs/ns)",
        8.0 / fma
    );
    println!(
        "peak MAC rate int8 (vpmaddwd) / f32 (FMA): {:.2}",
        (16.0 / madd) / (8.0 / fma)
    );
    println!("mixed, multiply-accumulates per ns (six chains of each unless marked):");
    println!("  vpmaddwd alone                               {peak_i:.1}");
    println!("  vpmaddwd + vpaddd (the kernels' step, 12)    {kern_i:.1}");
    println!(
        "  vpmaddwd : FMA 1:1, no accumulate            {co:.1}   ({})",
        if co > 1.1 * peak_i {
            "more than vpmaddwd alone: the two co-issue"
        } else {
            "no more than vpmaddwd alone: no co-issue"
        }
    );
    println!("  vpmaddwd + vpaddd : FMA 1:1 (a hybrid tile)  {hy11:.1}");
    println!("  vpmaddwd + vpaddd : FMA 6:4                  {hy64:.1}");
    println!("  vpmaddwd + vpaddd : FMA 6:1                  {hy61:.1}");
    println!(
        "hybrid gain over the int8 step: {:.2}x at best",
        hy11.max(hy64).max(hy61) / kern_i
    );
    println!("vpmaddubsw (u8 x i8, pairs summed with i16 saturation):");
    println!(
        "  vpmaddubsw alone               {maddubs:.3} ns   ({:.1} u8 x i8 products/ns)",
        32.0 / maddubs
    );
    println!(
        "  vpmaddubsw + vpmaddwd          {maddubs_wd:.3} ns   (interleaved; {})",
        ports(maddubs_wd, maddubs, madd)
    );
    println!(
        "  vpmaddubsw, vpmaddwd by ones, vpaddd (a u8 kernel's step)  {u8_madd:.1} MACs/ns \
         ({:.2}x the vpmaddwd step)",
        u8_madd / kern_i
    );
    println!(
        "  vpmaddubsw, widened by three shifts, two vpaddd            {u8_shift:.1} MACs/ns \
         ({:.2}x the vpmaddwd step)",
        u8_shift / kern_i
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
