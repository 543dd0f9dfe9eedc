//! Our RPE / APE against evo's own printed output (`evo_trajectories/evo_reference_output.txt`,
//! evo 1.38.1): every command listed there is re-run through `ivslam_host::eval` and every
//! statistic must agree. evo prints 6 decimals, so the tolerance is 1e-6 relative plus half a
//! unit of the last printed digit (5e-7); the full-precision comparison (1e-6 relative against
//! evo run in the same script) is `tests/scripts/evo_compare.sh`.

use ivslam_host::dataset::trajectory::{Format, Trajectory};
use ivslam_host::eval::{self, Align, Delta, Stats};
use std::path::Path;

struct Case {
    command: String,
    values: Vec<(String, f64)>,
}

fn parse_reference(text: &str) -> Vec<Case> {
    let mut cases: Vec<Case> = Vec::new();
    for line in text.lines() {
        if let Some(cmd) = line.strip_prefix("### ") {
            cases.push(Case {
                command: cmd.trim().to_string(),
                values: Vec::new(),
            });
            continue;
        }
        let mut it = line.split_whitespace();
        if let (Some(k), Some(v), None) = (it.next(), it.next(), it.next()) {
            if let (Some(c), Ok(x)) = (cases.last_mut(), v.parse::<f64>()) {
                c.values.push((k.to_string(), x));
            }
        }
    }
    cases
}

/// Runs one evo command line with our implementation; returns its statistics.
fn run_like_evo(dir: &Path, command: &str) -> Stats {
    let args: Vec<&str> = command.split_whitespace().collect();
    let tool = args[0].rsplit('/').next().unwrap();
    let mode = args[1];
    let (ref_path, est_path) = (dir.join(args[2]), dir.join(args[3]));
    let flags = &args[4..];
    let flag_val = |name: &str| {
        flags
            .iter()
            .position(|f| *f == name)
            .map(|i| flags[i + 1].to_string())
    };
    let (gt, est) = match mode {
        "kitti" => (
            Trajectory::read(&ref_path, Format::Kitti).unwrap(),
            Trajectory::read(&est_path, Format::Kitti).unwrap(),
        ),
        "tum" | "euroc" => {
            let fmt = if mode == "euroc" {
                Format::Euroc
            } else {
                Format::Tum
            };
            let g = Trajectory::read(&ref_path, fmt).unwrap();
            let e = Trajectory::read(&est_path, Format::Tum).unwrap();
            eval::associate(&g, &e, eval::EVO_T_MAX_DIFF_S).unwrap()
        }
        m => panic!("unknown evo mode {m}"),
    };
    match tool {
        "evo_ape" => {
            let align = if flags.contains(&"-as") {
                Align::Sim3
            } else if flags.contains(&"-a") {
                Align::Se3
            } else {
                Align::None
            };
            eval::stats(&eval::ape(&gt, &est, align).unwrap().errors_m)
        }
        "evo_rpe" => {
            let d: f64 = flag_val("--delta").unwrap().parse().unwrap();
            let delta = match flag_val("--delta_unit").as_deref() {
                Some("m") => Delta::Meters(d),
                Some("f") | None => Delta::Frames(d as usize),
                Some(u) => panic!("unit {u}"),
            };
            let r = eval::rpe(&gt, &est, delta).unwrap();
            match flag_val("--pose_relation").as_deref() {
                Some("angle_deg") => eval::stats(&r.rot_deg),
                None | Some("trans_part") => eval::stats(&r.trans_m),
                Some(p) => panic!("relation {p}"),
            }
        }
        t => panic!("unknown tool {t}"),
    }
}

#[test]
fn reproduces_every_number_evo_printed() {
    let Some(dir) = ivslam_tests::dataset("evo_trajectories") else {
        return;
    };
    let text = std::fs::read_to_string(dir.join("evo_reference_output.txt")).unwrap();
    let cases = parse_reference(&text);
    assert_eq!(cases.len(), 13, "the reference lists 13 commands");
    let mut checked = 0;
    for c in &cases {
        let s = run_like_evo(&dir, &c.command);
        assert_eq!(c.values.len(), 7, "{}", c.command);
        for (k, expect) in &c.values {
            let got = match k.as_str() {
                "max" => s.max,
                "mean" => s.mean,
                "median" => s.median,
                "min" => s.min,
                "rmse" => s.rmse,
                "sse" => s.sse,
                "std" => s.std,
                other => panic!("unknown statistic {other}"),
            };
            let tol = 1e-6 * expect.abs() + 5e-7;
            assert!(
                (got - expect).abs() <= tol,
                "{}: {k} = {got:.9}, evo printed {expect} (|diff| {:.3e} > {tol:.3e})",
                c.command,
                (got - expect).abs()
            );
            checked += 1;
        }
    }
    assert_eq!(checked, 91);
}
