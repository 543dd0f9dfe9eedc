//! Procedural noise for the synthetic world: integer hashing, gradient noise and band-limited
//! fractal sums.
//!
//! Anti-aliasing of textures is analytic: every fractal sum is told the sample's footprint (the
//! world size of the area one sample covers) and fades out each octave whose period is not at
//! least [`AA_FULL_PERIODS`] footprints long, so no texture frequency above the sampling rate
//! survives and features stay stable from frame to frame.

/// An octave is kept whole when its period is at least this many footprints.
pub const AA_FULL_PERIODS: f32 = 3.0;
/// An octave is gone when its period is at most this many footprints (linear fade between).
pub const AA_ZERO_PERIODS: f32 = 2.0;

/// 32-bit integer hash (lowbias32 by C. Wellons), deterministic on every target.
#[inline]
pub fn hash32(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^= x >> 16;
    x
}

/// Hash of a 2-D lattice point and a seed.
#[inline]
pub fn hash2(x: i32, y: i32, seed: u32) -> u32 {
    hash32(
        (x as u32).wrapping_mul(0x8da6_b343) ^ hash32((y as u32).wrapping_mul(0xd816_3841) ^ seed),
    )
}

/// Hash of a 3-D lattice point and a seed.
#[inline]
pub fn hash3(x: i32, y: i32, z: i32, seed: u32) -> u32 {
    hash2(x, y, hash32((z as u32).wrapping_mul(0xcb1a_b31f) ^ seed))
}

/// Uniform in [0, 1) from a hash.
#[inline]
pub fn unit(h: u32) -> f32 {
    (h >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// `floor` for values well inside the i32 range, without a libm call (x86-64 without SSE4.1
/// has no rounding instruction).
#[inline]
pub fn floor_i32(x: f32) -> i32 {
    let i = x as i32;
    if (i as f32) > x {
        i - 1
    } else {
        i
    }
}

#[inline]
fn fade(t: f32) -> f32 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

/// `x·gx + y·gy` for one of 8 gradient directions picked by `h & 7`: `±x ± y` (0‥3), `±x`
/// (4, 5), `±y` (6, 7); bit 0 signs the `y` term (or the single term), bit 1 signs `x` (or
/// picks `y`). Written without branches so that [`gradient2_lanes`] vectorises; the same bits
/// as the table `0 => x + y, 1 => x - y, 2 => -x + y, 3 => -x - y, 4 => x, 5 => -x, 6 => y,
/// _ => -y` (IEEE negation is a sign flip and `a - b` is `a + (-b)`; a test checks it).
#[inline(always)]
fn grad2(h: u32, x: f32, y: f32) -> f32 {
    let s0 = (h & 1) << 31;
    let s1 = (h & 2) << 30;
    let (xb, yb) = (x.to_bits(), y.to_bits());
    let sum = f32::from_bits(xb ^ s1) + f32::from_bits(yb ^ s0);
    let pick_y = 0u32.wrapping_sub((h >> 1) & 1);
    let one = ((xb & !pick_y) | (yb & pick_y)) ^ s0;
    let single = 0u32.wrapping_sub((h >> 2) & 1);
    f32::from_bits((sum.to_bits() & !single) | (one & single))
}

/// 2-D gradient noise, roughly in [-1, 1], zero mean, period-1 lattice.
#[inline(always)]
pub fn gradient2(x: f32, y: f32, seed: u32) -> f32 {
    let (xi, yi) = (floor_i32(x), floor_i32(y));
    gradient2_in(x, y, xi, yi, seed)
}

/// [`gradient2`] at `(x, y)` in lattice cell `(xi, yi)` = `(⌊x⌋, ⌊y⌋)`.
#[inline(always)]
fn gradient2_in(x: f32, y: f32, xi: i32, yi: i32, seed: u32) -> f32 {
    let (xf, yf) = (xi as f32, yi as f32);
    let (fx, fy) = (x - xf, y - yf);
    let (u, v) = (fade(fx), fade(fy));
    // Wrapping adds: the same values, and no overflow check (which, in builds that check,
    // would keep `gradient2_lanes` from vectorising).
    let (xj, yj) = (xi.wrapping_add(1), yi.wrapping_add(1));
    let n00 = grad2(hash2(xi, yi, seed), fx, fy);
    let n10 = grad2(hash2(xj, yi, seed), fx - 1.0, fy);
    let n01 = grad2(hash2(xi, yj, seed), fx, fy - 1.0);
    let n11 = grad2(hash2(xj, yj, seed), fx - 1.0, fy - 1.0);
    let a = n00 + u * (n10 - n00);
    let b = n01 + u * (n11 - n01);
    a + v * (b - a)
}

/// 3-D value noise in [-1, 1], zero mean, period-1 lattice.
pub fn value3(x: f32, y: f32, z: f32, seed: u32) -> f32 {
    let (xi, yi, zi) = (floor_i32(x), floor_i32(y), floor_i32(z));
    let (xf, yf, zf) = (xi as f32, yi as f32, zi as f32);
    let (u, v, w) = (fade(x - xf), fade(y - yf), fade(z - zf));
    let c = |dx: i32, dy: i32, dz: i32| unit(hash3(xi + dx, yi + dy, zi + dz, seed)) * 2.0 - 1.0;
    let l = |a: f32, b: f32, t: f32| a + t * (b - a);
    let x00 = l(c(0, 0, 0), c(1, 0, 0), u);
    let x10 = l(c(0, 1, 0), c(1, 1, 0), u);
    let x01 = l(c(0, 0, 1), c(1, 0, 1), u);
    let x11 = l(c(0, 1, 1), c(1, 1, 1), u);
    l(l(x00, x10, v), l(x01, x11, v), w)
}

/// Weight of an octave of period `period` for a sample of size `footprint` (see module docs).
#[inline]
pub fn aa_weight(period: f32, footprint: f32) -> f32 {
    let r = period / footprint.max(1e-6);
    ((r - AA_ZERO_PERIODS) / (AA_FULL_PERIODS - AA_ZERO_PERIODS)).clamp(0.0, 1.0)
}

/// Octaves of [`fbm2`] evaluated side by side, as one vector of [`gradient2`].
const LANES: usize = 8;

/// Below this magnitude `⌊v⌋` is found exactly by [`floor_small`].
const FLOOR_SMALL_LIMIT: f32 = 4_194_304.0; // 2²²

/// `⌊v⌋` as an integer for `|v| <` [`FLOOR_SMALL_LIMIT`], with float operations and a bit cast
/// only (so it vectorises, unlike the saturating `as i32`): adding 1.5·2²³ to an integer of
/// magnitude below 2²² is exact and leaves that integer in the low mantissa bits.
#[inline(always)]
fn floor_small(v: f32) -> i32 {
    const MAGIC: f32 = 12_582_912.0; // 1.5 · 2²³
    ((v.floor() + MAGIC).to_bits() as i32).wrapping_sub(MAGIC.to_bits() as i32)
}

/// [`gradient2`] of `LANES` points at once: a loop LLVM turns into vector code (no branch in
/// it), for points within ±[`FLOOR_SMALL_LIMIT`]; others take the scalar [`floor_i32`].
#[inline(never)]
fn gradient2_lanes(x: &[f32; LANES], y: &[f32; LANES], seed: &[u32; LANES]) -> [f32; LANES] {
    let mut g = [0.0; LANES];
    // NaN is not below the limit either.
    if !x.iter().chain(y).all(|v| v.abs() < FLOOR_SMALL_LIMIT) {
        for l in 0..LANES {
            g[l] = gradient2(x[l], y[l], seed[l]);
        }
        return g;
    }
    for l in 0..LANES {
        g[l] = gradient2_in(x[l], y[l], floor_small(x[l]), floor_small(y[l]), seed[l]);
    }
    g
}

/// Band-limited fractal sum of 2-D gradient noise: octaves of period `base_period / 2^k`,
/// amplitude `gain^k`, `octaves` of them.
///
/// The octaves' noise is computed up to eight at a time, then summed one by one in octave
/// order, so the sum is the same bits as a plain loop over the octaves (a test checks it).
pub fn fbm2(
    x: f32,
    y: f32,
    base_period: f32,
    octaves: u32,
    gain: f32,
    footprint: f32,
    seed: u32,
) -> f32 {
    let mut sum = 0.0;
    let mut amp = 1.0;
    let mut period = base_period;
    let mut k = 0;
    loop {
        // The next octaves up to the first one the footprint fades out: weight × amplitude and
        // lattice coordinates of each.
        let (mut wa, mut xs, mut ys, mut seeds) =
            ([0.0; LANES], [0.0; LANES], [0.0; LANES], [0; LANES]);
        let mut n = 0;
        let mut faded = false;
        while n < LANES && k < octaves {
            let w = aa_weight(period, footprint);
            if w <= 0.0 {
                faded = true;
                break;
            }
            wa[n] = w * amp;
            xs[n] = x / period;
            ys[n] = y / period;
            seeds[n] = seed.wrapping_add(k * 0x9e37);
            amp *= gain;
            period *= 0.5;
            n += 1;
            k += 1;
        }
        if n > 1 {
            let g = gradient2_lanes(&xs, &ys, &seeds);
            for j in 0..n {
                sum += wa[j] * g[j];
            }
        } else {
            for j in 0..n {
                sum += wa[j] * gradient2(xs[j], ys[j], seeds[j]);
            }
        }
        if faded || k >= octaves {
            return sum;
        }
    }
}

/// Band-limited fractal sum of 3-D value noise (for volumes such as foliage).
pub fn fbm3(
    p: [f32; 3],
    base_period: f32,
    octaves: u32,
    gain: f32,
    footprint: f32,
    seed: u32,
) -> f32 {
    let mut sum = 0.0;
    let mut amp = 1.0;
    let mut period = base_period;
    for k in 0..octaves {
        let w = aa_weight(period, footprint);
        if w <= 0.0 {
            break;
        }
        sum += w
            * amp
            * value3(
                p[0] / period,
                p[1] / period,
                p[2] / period,
                seed.wrapping_add(k * 0x9e37),
            );
        amp *= gain;
        period *= 0.5;
    }
    sum
}

/// A box-filtered step from 0 to 1 at `edge` for a sample of width `footprint`: the exact mean
/// of the step over `[x - fp/2, x + fp/2]` (a linear ramp), so lines and edges of patterns
/// are anti-aliased instead of stair-stepped.
#[inline]
pub fn filtered_step(edge: f32, x: f32, footprint: f32) -> f32 {
    let fp = footprint.max(1e-6);
    ((x - edge) / fp + 0.5).clamp(0.0, 1.0)
}

/// A band-limited "line" pattern: 1 inside lines of width `width` repeating every `period`,
/// 0 elsewhere, box-filtered by `footprint`; fades to its mean (`width / period`) when the
/// period shrinks below the footprint limit.
pub fn filtered_lines(x: f32, period: f32, width: f32, footprint: f32) -> f32 {
    let mean = width / period;
    let w = aa_weight(period, footprint);
    if w <= 0.0 {
        return mean;
    }
    let f = x / period - (x / period).floor(); // [0, 1)
    let fp = footprint / period;
    let wr = width / period;
    // A line occupies [0, wr); two edges (rise at 0 / 1, fall at wr).
    let v = filtered_step(0.0, f, fp) - filtered_step(wr, f, fp) + filtered_step(1.0, f, fp);
    mean + w * (v.clamp(0.0, 1.0) - mean)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn octaves_above_the_sampling_limit_vanish() {
        // A footprint larger than the finest kept period: the sum equals the sum of the
        // coarse octaves only.
        let coarse = fbm2(1.3, 2.7, 1.0, 2, 0.5, 0.01, 7);
        let all = fbm2(1.3, 2.7, 1.0, 10, 0.5, 0.125, 7); // periods ≤ 0.25 fade fully at fp 0.125
        assert_eq!(coarse, all);
        assert_eq!(aa_weight(1.0, 0.5), 0.0);
        assert_eq!(aa_weight(1.0, 0.25), 1.0);
    }

    #[test]
    fn noise_is_bounded_and_deterministic() {
        let mut lo: f32 = 0.0;
        let mut hi: f32 = 0.0;
        for i in 0..1000 {
            let v = gradient2(i as f32 * 0.37, i as f32 * 0.11, 3);
            lo = lo.min(v);
            hi = hi.max(v);
            assert_eq!(v, gradient2(i as f32 * 0.37, i as f32 * 0.11, 3));
        }
        assert!(lo >= -1.5 && hi <= 1.5 && hi - lo > 0.8);
    }

    /// The direction table `grad2` replaces.
    fn grad2_table(h: u32, x: f32, y: f32) -> f32 {
        match h & 7 {
            0 => x + y,
            1 => x - y,
            2 => -x + y,
            3 => -x - y,
            4 => x,
            5 => -x,
            6 => y,
            _ => -y,
        }
    }

    /// `fbm2` as a plain loop over the octaves, one scalar `gradient2` each.
    fn fbm2_plain(x: f32, y: f32, base: f32, octaves: u32, gain: f32, fp: f32, seed: u32) -> f32 {
        let (mut sum, mut amp, mut period) = (0.0, 1.0, base);
        for k in 0..octaves {
            let w = aa_weight(period, fp);
            if w <= 0.0 {
                break;
            }
            sum += w * amp * gradient2(x / period, y / period, seed.wrapping_add(k * 0x9e37));
            amp *= gain;
            period *= 0.5;
        }
        sum
    }

    fn same(a: f32, b: f32) -> bool {
        a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
    }

    #[test]
    fn branch_free_gradients_are_the_table_bit_for_bit() {
        let special = [
            0.0f32,
            1.0,
            0.5,
            f32::MIN_POSITIVE,
            1e-40,
            f32::MAX,
            f32::INFINITY,
        ];
        let mut vals: Vec<f32> = special.iter().flat_map(|&v| [v, -v]).collect();
        let mut h = 0x1234_5678u32;
        for _ in 0..2000 {
            h = hash32(h);
            vals.push((h >> 8) as f32 / 16_777_216.0 - 0.5);
            vals.push(f32::from_bits(h));
        }
        for (i, &x) in vals.iter().enumerate() {
            for &y in vals.iter().skip(i % 7).step_by(97) {
                for h in 0..16 {
                    let (a, b) = (grad2(h, x, y), grad2_table(h, x, y));
                    assert!(same(a, b), "h {h}, x {x:e}, y {y:e}: {a:e} vs {b:e}");
                }
            }
        }
    }

    #[test]
    fn small_floor_is_floor_within_its_limit() {
        let mut h = 99u32;
        for i in 0..200_000 {
            h = hash32(h);
            // Magnitudes spread over 2⁻⁸‥2²², both signs, plus integers and their neighbours.
            let v = (h >> 9) as f32 / 8_388_608.0 * 2f32.powi((i % 31) - 8);
            let v = if h & 1 == 0 { v } else { -v };
            for v in [v, v.floor(), v.floor().next_up(), v.floor().next_down()] {
                if v.abs() < FLOOR_SMALL_LIMIT {
                    assert_eq!(floor_small(v), floor_i32(v), "{v:e}");
                }
            }
        }
    }

    #[test]
    fn fbm2_is_the_plain_octave_loop_bit_for_bit() {
        let mut h = 7u32;
        let mut r = || {
            h = hash32(h);
            (h >> 8) as f32 / 16_777_216.0
        };
        for i in 0..20_000 {
            // World coordinates up to ±2 km (beyond the fast range at fine octaves), a few up to
            // ±100 km (within `floor_i32`'s range at every octave the footprint keeps).
            let scale = if i % 50 == 0 { 2e5 } else { 4000.0 };
            let (x, y) = ((r() - 0.5) * scale, (r() - 0.5) * scale);
            let base = 0.02 + 6.0 * r();
            let octaves = (i % 11) as u32;
            let gain = 0.3 + 0.5 * r();
            let fp = 1e-4 + 0.2 * r() * r();
            let seed = (r() * 4e9) as u32;
            let (a, b) = (
                fbm2(x, y, base, octaves, gain, fp, seed),
                fbm2_plain(x, y, base, octaves, gain, fp, seed),
            );
            assert!(
                same(a, b),
                "fbm2({x}, {y}, {base}, {octaves}, {gain}, {fp}): {a} vs {b}"
            );
        }
        // NaN takes the scalar path.
        let nan = fbm2(f32::NAN, 1.5, 1.0, 5, 0.5, 0.01, 3);
        assert!(same(nan, fbm2_plain(f32::NAN, 1.5, 1.0, 5, 0.5, 0.01, 3)));
    }

    #[test]
    fn filtered_lines_average_to_the_duty_cycle() {
        let n = 10_000;
        let mean: f32 = (0..n)
            .map(|i| filtered_lines(i as f32 * 0.0137, 1.0, 0.2, 0.05))
            .sum::<f32>()
            / n as f32;
        assert!((mean - 0.2).abs() < 0.01, "{mean}");
        assert_eq!(filtered_lines(0.3, 1.0, 0.2, 10.0), 0.2);
    }
}
