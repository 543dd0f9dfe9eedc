//! `ivslam eval` end to end: JSON field names and values, failure segments, the plot.

use ivslam_host::cmd::eval::{run, Args};
use std::path::PathBuf;

fn args(gt: PathBuf, est: PathBuf, out: &std::path::Path) -> Args {
    Args {
        gt,
        est,
        format: None,
        gt_format: None,
        delta: Some(10.0),
        delta_unit: "m".into(),
        failures: None,
        max_diff: 0.01,
        json: Some(out.join("m.json")),
        plot: Some(out.join("p.png")),
    }
}

#[test]
fn eval_writes_the_issue_fields_and_a_plot() {
    let Some(dir) = ivslam_tests::dataset("evo_trajectories") else {
        return;
    };
    let out = std::env::temp_dir().join(format!("ivslam-eval-{}", std::process::id()));
    std::fs::create_dir_all(&out).unwrap();
    let mut a = args(
        dir.join("KITTI_00_gt.txt"),
        dir.join("KITTI_00_ORB.txt"),
        &out,
    );
    run(&a).unwrap();
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("m.json")).unwrap()).unwrap();
    for k in [
        "rpe_trans_rmse_m",
        "rpe_trans_pct",
        "rpe_rot_rmse_deg",
        "rpe_rot_deg_per_m",
        "ape_se3_rmse_m",
        "ape_sim3_rmse_m",
        "failures",
        "length_m",
        "mdbf_m",
        "pairs",
    ] {
        assert!(j.get(k).is_some(), "JSON lacks {k}");
    }
    let f = |k: &str| j[k].as_f64().unwrap();
    // evo_rpe --delta 10 --delta_unit m: rmse 0.236763; evo_ape -a: rmse 1.303450.
    assert!((f("rpe_trans_rmse_m") - 0.236763).abs() < 5e-7);
    assert!((f("rpe_trans_pct") - 2.36763).abs() < 5e-5);
    assert!((f("ape_se3_rmse_m") - 1.303450).abs() < 5e-7);
    assert_eq!(j["failures"].as_u64(), Some(0));
    assert!((f("mdbf_m") - f("length_m")).abs() < 1e-9);
    let png = image::open(out.join("p.png")).unwrap();
    assert_eq!((png.width(), png.height()), (1600, 760));

    // Failures split the run; segments are evaluated on their own.
    std::fs::write(out.join("fail.txt"), "# frame indices\n1500\n3200\n").unwrap();
    a.failures = Some(out.join("fail.txt"));
    run(&a).unwrap();
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("m.json")).unwrap()).unwrap();
    assert_eq!(j["failures"].as_u64(), Some(2));
    assert_eq!(j["segments"].as_array().unwrap().len(), 3);
    let mdbf = j["mdbf_m"].as_f64().unwrap();
    assert!((mdbf - j["length_m"].as_f64().unwrap() / 2.0).abs() < 1e-9);

    // Clear errors: KITTI files of different lengths, a bad failures file.
    let mut b = args(
        dir.join("KITTI_00_gt.txt"),
        dir.join("fr2_desk_ORB.txt"),
        &out,
    );
    let e = format!("{:#}", run(&b).unwrap_err());
    assert!(e.contains("must be KITTI"), "{e}");
    std::fs::write(out.join("bad.txt"), "12 13\n").unwrap();
    b.est = dir.join("KITTI_00_ORB.txt");
    b.failures = Some(out.join("bad.txt"));
    let e = format!("{:#}", run(&b).unwrap_err());
    assert!(e.contains("bad.txt:1"), "{e}");
    let _ = std::fs::remove_dir_all(&out);
}
