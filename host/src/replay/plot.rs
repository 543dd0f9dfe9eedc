//! Plain-SVG plots of a replay (no plotting dependency): the trajectory seen from above (x–z of
//! the first camera frame, the ground plane for a forward-looking camera) next to the ground
//! truth, with failure events marked; and the per-frame feature / inlier counts.

use std::fmt::Write;

/// One polyline series.
pub struct Series<'a> {
    /// Legend label.
    pub label: &'a str,
    /// SVG colour.
    pub colour: &'a str,
    /// Points (x, y) in data units; a `None` breaks the line.
    pub points: &'a [Option<(f64, f64)>],
}

/// A line plot with equal axis scales when `equal` (for trajectories).
pub fn line_plot(
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
    markers: &[(f64, f64)],
    equal: bool,
) -> String {
    let (w, h, m) = (720.0, 520.0, 60.0);
    let mut xs = (f64::INFINITY, f64::NEG_INFINITY);
    let mut ys = (f64::INFINITY, f64::NEG_INFINITY);
    for s in series {
        for &(x, y) in s.points.iter().flatten() {
            if x.is_finite() && y.is_finite() {
                xs = (xs.0.min(x), xs.1.max(x));
                ys = (ys.0.min(y), ys.1.max(y));
            }
        }
    }
    if !xs.0.is_finite() {
        xs = (0.0, 1.0);
        ys = (0.0, 1.0);
    }
    let pad = |r: (f64, f64)| {
        let d = (r.1 - r.0).max(1e-6);
        (r.0 - 0.05 * d, r.1 + 0.05 * d)
    };
    let (mut xs, mut ys) = (pad(xs), pad(ys));
    let (pw, ph) = (w - 2.0 * m, h - 2.0 * m);
    if equal {
        let sx = (xs.1 - xs.0) / pw;
        let sy = (ys.1 - ys.0) / ph;
        let s = sx.max(sy);
        let cx = 0.5 * (xs.0 + xs.1);
        let cy = 0.5 * (ys.0 + ys.1);
        xs = (cx - 0.5 * s * pw, cx + 0.5 * s * pw);
        ys = (cy - 0.5 * s * ph, cy + 0.5 * s * ph);
    }
    let tx = |x: f64| m + (x - xs.0) / (xs.1 - xs.0) * pw;
    let ty = |y: f64| h - m - (y - ys.0) / (ys.1 - ys.0) * ph;
    let mut s = String::new();
    let _ = write!(
        s,
        r##"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">
<rect width="100%" height="100%" fill="white"/>
<text x="{}" y="24" text-anchor="middle" font-size="15">{}</text>
<rect x="{m}" y="{m}" width="{pw}" height="{ph}" fill="none" stroke="#444"/>
<text x="{}" y="{}" text-anchor="middle">{}</text>
<text x="16" y="{}" text-anchor="middle" transform="rotate(-90 16 {})">{}</text>
"##,
        w / 2.0,
        esc(title),
        w / 2.0,
        h - 14.0,
        esc(x_label),
        h / 2.0,
        h / 2.0,
        esc(y_label)
    );
    for k in 0..=4 {
        let fx = xs.0 + (xs.1 - xs.0) * k as f64 / 4.0;
        let fy = ys.0 + (ys.1 - ys.0) * k as f64 / 4.0;
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text><text x="{:.1}" y="{:.1}" text-anchor="end">{}</text>"#,
            tx(fx),
            h - m + 16.0,
            tick(fx),
            m - 6.0,
            ty(fy) + 4.0,
            tick(fy)
        );
    }
    for (k, se) in series.iter().enumerate() {
        let mut d = String::new();
        let mut pen_up = true;
        for p in se.points {
            match p {
                Some((x, y)) if x.is_finite() && y.is_finite() => {
                    let _ = write!(
                        d,
                        "{}{:.1},{:.1} ",
                        if pen_up { "M" } else { "L" },
                        tx(*x),
                        ty(*y)
                    );
                    pen_up = false;
                }
                _ => pen_up = true,
            }
        }
        let _ = writeln!(
            s,
            r#"<path d="{d}" fill="none" stroke="{}" stroke-width="1.6"/>
<text x="{:.1}" y="{:.1}" fill="{}">{}</text>"#,
            se.colour,
            m + 10.0,
            m + 18.0 + 16.0 * k as f64,
            se.colour,
            esc(se.label)
        );
    }
    for &(x, y) in markers {
        let _ = writeln!(
            s,
            r##"<circle cx="{:.1}" cy="{:.1}" r="5" fill="none" stroke="#d00" stroke-width="2"/>"##,
            tx(x),
            ty(y)
        );
    }
    if !markers.is_empty() {
        let _ = writeln!(
            s,
            r##"<text x="{:.1}" y="{:.1}" fill="#d00">○ failure</text>"##,
            m + 10.0,
            m + 18.0 + 16.0 * series.len() as f64
        );
    }
    s.push_str("</svg>\n");
    s
}

fn tick(v: f64) -> String {
    if v.abs() >= 100.0 {
        format!("{v:.0}")
    } else if v.abs() >= 1.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn svg_has_series_and_markers() {
        let pts = [Some((0.0, 0.0)), Some((1.0, 2.0)), None, Some((3.0, 1.0))];
        let s = line_plot(
            "t<1>",
            "x",
            "z",
            &[Series {
                label: "est",
                colour: "#06c",
                points: &pts,
            }],
            &[(1.0, 2.0)],
            true,
        );
        assert!(s.starts_with("<svg") && s.ends_with("</svg>\n"));
        assert_eq!(s.matches(" M").count() + s.matches("\"M").count(), 2);
        assert!(s.contains("t&lt;1&gt;") && s.contains("<circle"));
    }
}
