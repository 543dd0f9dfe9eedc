//! Bad input to `replay`: unreadable frames and a right image of another size are skipped,
//! counted and named; the rest of the sequence is still tracked and written. A calibration with
//! NaN or a non-positive baseline is an error before the first frame.

use ivslam_host::dataset;
use ivslam_host::replay::{self, Options};
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ivslam-bad-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The first `n` frames of kitti_seq1 in a KITTI-layout folder under `dir`.
fn copy_kitti(src: &Path, dir: &Path, n: usize) {
    for sub in ["image_l", "image_r"] {
        std::fs::create_dir_all(dir.join(sub)).unwrap();
        for i in 0..n {
            let f = format!("{i:06}.png");
            std::fs::copy(src.join(sub).join(&f), dir.join(sub).join(&f)).unwrap();
        }
    }
    std::fs::copy(src.join("calib.txt"), dir.join("calib.txt")).unwrap();
    let poses = std::fs::read_to_string(src.join("poses.txt")).unwrap();
    let keep: Vec<&str> = poses.lines().take(n).collect();
    std::fs::write(dir.join("poses.txt"), keep.join("\n") + "\n").unwrap();
}

#[test]
fn bad_frames_are_skipped_counted_and_named() {
    let Some(src) = ivslam_tests::dataset("kitti_seq1") else {
        return;
    };
    let dir = tmp("seq");
    copy_kitti(&src, &dir, 12);
    // Frame 4: not an image. Frame 7: right image of another size.
    std::fs::write(dir.join("image_l/000004.png"), b"not a png").unwrap();
    let small = image::GrayImage::new(100, 50);
    small.save(dir.join("image_r/000007.png")).unwrap();
    let seq = dataset::open(&format!("kitti:{}", dir.display())).unwrap();
    let out = dir.join("out");
    let s = replay::replay(
        seq.as_ref(),
        None,
        &Options {
            out: out.clone(),
            records: false,
            progress: false,
            max_frames: None,
            rpe_delta: None,
        },
    )
    .unwrap();
    let skipped: Vec<usize> = s.skipped.iter().map(|k| k.frame).collect();
    assert_eq!(skipped, [4, 7], "{:?}", s.skipped);
    assert!(
        s.skipped[0].reason.contains("000004.png"),
        "{}",
        s.skipped[0].reason
    );
    assert_eq!(s.posed, 10);
    assert_eq!(s.failures, 0);
    let tum = std::fs::read_to_string(out.join("trajectory.tum")).unwrap();
    assert_eq!(tum.lines().count(), 10);
    let fails = std::fs::read_to_string(out.join("failures.csv")).unwrap();
    assert_eq!(fails.lines().filter(|l| l.contains(",skip,")).count(), 2);
    // Not every frame has a pose: no KITTI-format trajectory.
    assert!(!out.join("trajectory.kitti").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_calibration_is_an_error_before_the_first_frame() {
    let Some(src) = ivslam_tests::dataset("kitti_seq1") else {
        return;
    };
    for (name, calib) in [
        (
            "nan",
            "nan 0 601.8873 0 0 707.0912 183.1104 0 0 0 1 0\n707.0912 0 601.8873 -379.8145 0 707.0912 183.1104 0 0 0 1 0\n",
        ),
        (
            "baseline",
            "707.0912 0 601.8873 0 0 707.0912 183.1104 0 0 0 1 0\n707.0912 0 601.8873 379.8145 0 707.0912 183.1104 0 0 0 1 0\n",
        ),
    ] {
        let dir = tmp(name);
        copy_kitti(&src, &dir, 3);
        std::fs::write(dir.join("calib.txt"), calib).unwrap();
        let r = dataset::open(&format!("kitti:{}", dir.display()));
        let e = match r {
            Err(e) => format!("{e:#}"),
            Ok(seq) => {
                let out = dir.join("out");
                let r = replay::replay(
                    seq.as_ref(),
                    None,
                    &Options {
                        out,
                        records: false,
                        progress: false,
                        max_frames: None,
                        rpe_delta: None,
                    },
                );
                format!("{:#}", r.expect_err("a bad calibration must not replay"))
            }
        };
        assert!(e.contains("calib"), "{name}: {e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
