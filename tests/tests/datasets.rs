//! Dataset readers on the real data in `../shared/data` (skipped with a message when absent).

use ivslam_host::dataset::{self, StereoSequence};

#[test]
fn kitti_seq1_opens_with_unlabelled_calib_and_no_times() {
    let Some(dir) = ivslam_tests::dataset("kitti_seq1") else {
        return;
    };
    let seq = dataset::open(&format!("kitti:{}", dir.display())).unwrap();
    assert_eq!(seq.len(), 51);
    assert_eq!(seq.image_size(), (1226, 370));
    let cam = seq.camera();
    assert!((cam.fx() - 707.0912).abs() < 1e-9 && (cam.cy() - 183.1104).abs() < 1e-9);
    assert!((cam.baseline_m() - 379.8145 / 707.0912).abs() < 1e-12);
    // No times.txt: 10 Hz.
    assert!((seq.timestamp(50).unwrap() - 5.0).abs() < 1e-12);
    let gt = seq.ground_truth().unwrap();
    assert_eq!(gt.len(), 51);
    // ~1.2 m per frame forward (README), along +z of cam0.
    assert!((gt[1].1.trans.z - 1.198998).abs() < 1e-6);
    let f = seq.frame(7).unwrap();
    assert_eq!(f.left.dimensions(), (1226, 370));
    assert_eq!(f.right.dimensions(), (1226, 370));
    assert!(seq.frame(51).is_err());
    // A bare folder is recognised too.
    assert_eq!(dataset::open(&dir.display().to_string()).unwrap().len(), 51);
}

#[test]
fn euroc_micro_opens_rectified_with_ground_truth() {
    let Some(dir) = ivslam_tests::dataset("euroc_v101_micro") else {
        return;
    };
    let gt = dir.join("groundtruth/V1_01_easy_vicon2gt_full_tum.txt");
    let seq = dataset::open(&format!("euroc:{}#gt={}", dir.display(), gt.display())).unwrap();
    assert_eq!(seq.len(), 95);
    assert_eq!(seq.image_size(), (752, 480));
    let cam = seq.camera();
    // Baseline from the two T_BS (README: 0.1101 m).
    assert!(
        (cam.baseline_m() - 0.1101).abs() < 5e-4,
        "{}",
        cam.baseline_m()
    );
    // alpha = 0 crops the barrel-distorted border: focal below the raw 457 px.
    assert!(cam.fx() > 380.0 && cam.fx() < 457.0, "{}", cam.fx());
    assert!((seq.timestamp(0).unwrap() - 1_403_715_273.262_143).abs() < 1e-6);
    let f = seq.frame(0).unwrap();
    assert_eq!(f.left.dimensions(), (752, 480));
    eprintln!("rectified EuRoC camera: {cam:?}");
    if let Some(out) = std::env::var_os("IVSLAM_DEBUG_OUT") {
        f.left
            .save(std::path::Path::new(&out).join("euroc_rect_left.png"))
            .unwrap();
        f.right
            .save(std::path::Path::new(&out).join("euroc_rect_right.png"))
            .unwrap();
    }
    // Ground truth of every frame (vicon2gt is at the camera stamps) and the MAV stands still.
    let p0 = seq.frame_ground_truth(0).unwrap();
    let p94 = seq.frame_ground_truth(94).unwrap();
    assert!((p0.trans - p94.trans).norm() < 0.003);
    // The rectified camera looks roughly where cam0 looks: its optical axis in the body frame
    // is cam0's z axis of T_BS (0.0041, 0.0257, 0.9997) turned by less than a degree.
    let gt_body = ivslam_host::dataset::trajectory::read_tum(&gt).unwrap();
    let body = gt_body.poses[0].to_se3().unwrap();
    let body_from_rect = body.inverse() * p0;
    let z = body_from_rect.rot.matrix().column(2).into_owned();
    assert!(
        z.dot(&nalgebra::Vector3::new(0.00414, 0.02572, 0.99966)) > 0.9998,
        "{z}"
    );
    // The same ground truth as EuRoC CSV (t_ns, p, q_wxyz, ...) gives the same poses.
    let csv = dir.join("groundtruth/V1_01_easy_vicon2gt_full.csv");
    let seq_csv = dataset::open(&format!("euroc:{}#gt={}", dir.display(), csv.display())).unwrap();
    let q0 = seq_csv.frame_ground_truth(0).unwrap();
    assert!(
        (q0.trans - p0.trans).norm() < 2e-6,
        "{} vs {}",
        q0.trans,
        p0.trans
    );
    assert!((q0.rot.matrix() - p0.rot.matrix()).norm() < 1e-5);
    // Without ground truth the sequence still opens.
    let plain = dataset::open(&format!("euroc:{}", dir.display())).unwrap();
    assert!(plain.ground_truth().is_none());
}

#[test]
fn bad_inputs_give_errors_that_name_the_file() {
    let tmp = std::env::temp_dir().join(format!("ivslam-ds-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(tmp.join("image_0")).unwrap();
    std::fs::create_dir_all(tmp.join("image_1")).unwrap();
    let img = image::GrayImage::new(8, 6);
    for i in 0..3 {
        img.save(tmp.join(format!("image_0/{i:06}.png"))).unwrap();
        img.save(tmp.join(format!("image_1/{i:06}.png"))).unwrap();
    }
    let e = |r: anyhow::Result<Box<dyn StereoSequence>>| format!("{:#}", r.err().unwrap());
    let spec = format!("kitti:{}", tmp.display());
    assert!(e(dataset::open(&spec)).contains("calib.txt"));
    std::fs::write(
        tmp.join("calib.txt"),
        "P0: 100 0 4 0 0 100 3 0 0 0 1 0\nP1: 100 0 4 -10 0 100 3 0 0 0 1 0\n",
    )
    .unwrap();
    assert_eq!(dataset::open(&spec).unwrap().camera().baseline_m(), 0.1);
    std::fs::write(tmp.join("times.txt"), "0\n0.1\n0.1\n").unwrap();
    let msg = e(dataset::open(&spec));
    assert!(
        msg.contains("times.txt:3") && msg.contains("does not increase"),
        "{msg}"
    );
    std::fs::write(tmp.join("times.txt"), "0\n0.1\n").unwrap();
    let msg = e(dataset::open(&spec));
    assert!(msg.contains("2 times for 3 frames"), "{msg}");
    std::fs::write(tmp.join("times.txt"), "0\n0.1\n0.2\n").unwrap();
    std::fs::write(tmp.join("poses.txt"), "1 0 0 0 0 1 0 0 0 0 1 0\n").unwrap();
    let msg = e(dataset::open(&spec));
    assert!(
        msg.contains("poses.txt") && msg.contains("1 poses for 3 frames"),
        "{msg}"
    );
    std::fs::remove_file(tmp.join("poses.txt")).unwrap();
    image::GrayImage::new(9, 6)
        .save(tmp.join("image_1/000002.png"))
        .unwrap();
    let seq = dataset::open(&spec).unwrap();
    let msg = format!("{:#}", seq.frame(2).unwrap_err());
    assert!(
        msg.contains("image_1/000002.png") && msg.contains("9x6"),
        "{msg}"
    );
    std::fs::remove_file(tmp.join("image_1/000001.png")).unwrap();
    let msg = e(dataset::open(&spec));
    assert!(msg.contains("3 left images but 2 right"), "{msg}");
    let _ = std::fs::remove_dir_all(&tmp);
}
