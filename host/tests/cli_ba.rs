//! `ivslam ba` end to end: a generated problem solves and the JSON report says so; bad files
//! fail with the file and line named, never a panic.

use ivslam_core::camera::StereoCamera;
use ivslam_core::geometry::Se3;
use nalgebra::{Vector3, Vector6};
use std::fmt::Write as _;
use std::process::Command;

fn ivslam() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ivslam"))
}

/// Three keyframes 0.5 m apart, 40 points, exact measurements; poses 1–2 and the points start
/// perturbed.
fn problem_text() -> String {
    let (fx, cx, cy, bf) = (500.0, 320.0, 240.0, 60.0);
    let cam = StereoCamera::new(fx, fx, cx, cy, bf / fx).unwrap();
    let mut t = String::from("# generated\n");
    writeln!(t, "camera {fx} {fx} {cx} {cy} {bf}").unwrap();
    let poses: Vec<Se3<f64>> = (0..3)
        .map(|k| {
            Se3::exp(&Vector6::new(
                0.0,
                0.0,
                -0.5 * k as f64,
                0.0,
                0.01 * k as f64,
                0.0,
            ))
        })
        .collect();
    let points: Vec<Vector3<f64>> = (0..40)
        .map(|j| {
            let j = j as f64;
            Vector3::new((j % 8.0) - 3.5, (j / 8.0).floor() - 2.0, 6.0 + (j % 5.0))
        })
        .collect();
    let mut obs = String::new();
    let mut m = 0;
    for (j, p) in points.iter().enumerate() {
        for (k, pose) in poses.iter().enumerate() {
            let z = cam.project_stereo(&pose.act(p)).unwrap();
            writeln!(obs, "obs {k} {j} {} {} {} {} 2.8 0", j % 3, z.x, z.y, z.z).unwrap();
            m += 1;
        }
    }
    writeln!(t, "counts 3 40 {m}").unwrap();
    for (k, pose) in poses.iter().enumerate() {
        // Angle-axis + translation of T_cw.
        let w = pose.rot.log();
        let init = if k == 0 {
            *pose
        } else {
            Se3::exp(&Vector6::new(0.03, -0.02, 0.05, 0.004, 0.0, -0.003)) * *pose
        };
        let wi = init.rot.log();
        writeln!(
            t,
            "pose {k} {} {} {} {} {} {} gt {} {} {} {} {} {}",
            wi.x,
            wi.y,
            wi.z,
            init.trans.x,
            init.trans.y,
            init.trans.z,
            w.x,
            w.y,
            w.z,
            pose.trans.x,
            pose.trans.y,
            pose.trans.z
        )
        .unwrap();
    }
    for (j, p) in points.iter().enumerate() {
        let q = p + Vector3::new(0.05, -0.03, 0.1);
        writeln!(
            t,
            "point {j} {} {} {} gt {} {} {}",
            q.x, q.y, q.z, p.x, p.y, p.z
        )
        .unwrap();
    }
    t + &obs
}

#[test]
fn solves_a_generated_problem_and_writes_json() {
    let dir = std::env::temp_dir().join(format!("ivslam-cli-ba-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("p.txt");
    std::fs::write(&file, problem_text()).unwrap();
    let json = dir.join("out.json");
    let out = ivslam()
        .arg("ba")
        .arg(&file)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("final cost") && stdout.contains("solve time"),
        "{stdout}"
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let initial = report["initial_cost"].as_f64().unwrap();
    let fin = report["final_cost"].as_f64().unwrap();
    assert!(initial > 1.0, "initial cost {initial}");
    assert!(fin < 1e-8 * initial, "final cost {fin} from {initial}");
    assert!(report["final_accuracy"]["position_rms_m"].as_f64().unwrap() < 1e-5);
    assert_eq!(report["observations"].as_u64(), Some(120));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_files_fail_cleanly() {
    let dir = std::env::temp_dir().join(format!("ivslam-cli-ba-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.txt");
    let text = problem_text().replacen("obs 1 0", "obs 9 0", 1);
    std::fs::write(&bad, text).unwrap();
    for (path, needle) in [
        (bad.clone(), "out of range"),
        (dir.join("missing.txt"), "cannot read"),
    ] {
        let out = ivslam().arg("ba").arg(&path).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{stderr}");
        assert!(
            stderr.contains(needle) && stderr.contains(path.to_str().unwrap()),
            "{stderr}"
        );
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
    std::fs::remove_dir_all(&dir).ok();
}
