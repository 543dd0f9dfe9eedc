//! A small independent matcher for the end-to-end tests: Shi–Tomasi corners and ZNCC patch
//! comparison (deliberately not the core's ORB, so tests do not depend on the code they feed).

use image::GrayImage;

/// Half size of the ZNCC patch (11×11).
pub const PATCH_R: i32 = 5;
/// Border kept free of corners, px.
pub const CORNER_MARGIN: i32 = 20;
/// Corners kept per image.
pub const MAX_CORNERS: usize = 300;

pub fn px(img: &GrayImage, x: i32, y: i32) -> f64 {
    img.get_pixel(x as u32, y as u32)[0] as f64
}

/// Shi–Tomasi corners (min eigenvalue of the 5×5 structure tensor) at least `CORNER_MARGIN`
/// from the border, 9×9 non-max suppression, strongest first.
pub fn corners(img: &GrayImage, min_score: f64) -> Vec<(i32, i32)> {
    let (w, h) = (img.width() as i32, img.height() as i32);
    let m = CORNER_MARGIN;
    let mut score = vec![0f64; (w * h) as usize];
    for y in m..h - m {
        for x in m..w - m {
            let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
            for dy in -2..=2 {
                for dx in -2..=2 {
                    let gx = px(img, x + dx + 1, y + dy) - px(img, x + dx - 1, y + dy);
                    let gy = px(img, x + dx, y + dy + 1) - px(img, x + dx, y + dy - 1);
                    a += gx * gx;
                    b += gx * gy;
                    c += gy * gy;
                }
            }
            let tr = a + c;
            let det = a * c - b * b;
            score[(y * w + x) as usize] = tr / 2.0 - ((tr * tr / 4.0 - det).max(0.0)).sqrt();
        }
    }
    let mut out = Vec::new();
    for y in m..h - m {
        for x in m..w - m {
            let s = score[(y * w + x) as usize];
            if s < min_score {
                continue;
            }
            let mut is_max = true;
            'n: for dy in -4..=4 {
                for dx in -4..=4 {
                    let o = score[((y + dy) * w + x + dx) as usize];
                    if o > s || (o == s && (dy, dx) < (0, 0)) {
                        is_max = false;
                        break 'n;
                    }
                }
            }
            if is_max {
                out.push((s, x, y));
            }
        }
    }
    out.sort_by(|a, b| b.0.total_cmp(&a.0).then((a.1, a.2).cmp(&(b.1, b.2))));
    out.into_iter()
        .take(MAX_CORNERS)
        .map(|(_, x, y)| (x, y))
        .collect()
}

pub fn zncc(l: &GrayImage, r: &GrayImage, xl: i32, yl: i32, xr: i32, yr: i32) -> f64 {
    let n = ((2 * PATCH_R + 1) * (2 * PATCH_R + 1)) as f64;
    let (mut sl, mut sr, mut sll, mut srr, mut slr) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for dy in -PATCH_R..=PATCH_R {
        for dx in -PATCH_R..=PATCH_R {
            let a = px(l, xl + dx, yl + dy);
            let b = px(r, xr + dx, yr + dy);
            sl += a;
            sr += b;
            sll += a * a;
            srr += b * b;
            slr += a * b;
        }
    }
    let cov = slr - sl * sr / n;
    let vl = sll - sl * sl / n;
    let vr = srr - sr * sr / n;
    if vl <= 1e-9 || vr <= 1e-9 {
        return -1.0;
    }
    cov / (vl * vr).sqrt()
}

/// Best ZNCC position of the left patch at (xl, yl) in `r` over a window, with sub-pixel
/// parabola refinement in x and y: (score, x, y).
pub fn best_match(
    l: &GrayImage,
    r: &GrayImage,
    xl: i32,
    yl: i32,
    xs: std::ops::RangeInclusive<i32>,
    ys: std::ops::RangeInclusive<i32>,
) -> Option<(f64, f64, f64)> {
    let (w, h) = (r.width() as i32, r.height() as i32);
    let mut best = (-2.0, 0, 0);
    for y in ys.clone() {
        for x in xs.clone() {
            if x - PATCH_R - 1 < 0
                || y - PATCH_R - 1 < 0
                || x + PATCH_R + 1 >= w
                || y + PATCH_R + 1 >= h
            {
                continue;
            }
            let s = zncc(l, r, xl, yl, x, y);
            if s > best.0 {
                best = (s, x, y);
            }
        }
    }
    let (s, x, y) = best;
    if s < -1.0 || x == *xs.start() || x == *xs.end() || y == *ys.start() || y == *ys.end() {
        return None; // nothing, or the best lies on the window border (not a true maximum)
    }
    let sub = |a: f64, b: f64| {
        let d = a - 2.0 * s + b;
        if d < 0.0 {
            (0.5 * (a - b) / d).clamp(-0.5, 0.5)
        } else {
            0.0
        }
    };
    let dx = sub(zncc(l, r, xl, yl, x - 1, y), zncc(l, r, xl, yl, x + 1, y));
    let dy = sub(zncc(l, r, xl, yl, x, y - 1), zncc(l, r, xl, yl, x, y + 1));
    Some((s, x as f64 + dx, y as f64 + dy))
}

/// Median of |v|.
pub fn median_abs(v: &[f64]) -> f64 {
    let mut a: Vec<f64> = v.iter().map(|x| x.abs()).collect();
    a.sort_by(|x, y| x.total_cmp(y));
    a[a.len() / 2]
}
