//! The synthetic world: same seed ⇒ same bytes, and the challenge masks agree with the geometry
//! (a labelled pixel's depth is the depth of the thing that produced the label).

use ivslam_host::dataset;
use ivslam_host::synth::render::{self, dynamic_distance, probe_left};
use ivslam_host::synth::world::{HitKind, Label};
use ivslam_host::synth::{self, Resolution, Sequence, SequenceId, Split, Suite};
use nalgebra::Vector3;
use std::path::{Path, PathBuf};

#[path = "support/matcher.rs"]
mod matcher;

fn tmp(name: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("ivslam-synth-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    p
}

fn files(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((
                    p.strip_prefix(dir).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                ));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn same_seed_gives_the_same_bytes() {
    let id = SequenceId::new(Suite::Challenging, Split::Train, 2).unwrap();
    let (a, b) = (tmp("a"), tmp("b"));
    // Generated twice from scratch (not one object written twice).
    for dir in [&a, &b] {
        let seq = Sequence::generate(id, Resolution::Qvga, Some(3)).unwrap();
        synth::write_sequence(&seq, dir, false).unwrap();
    }
    let (fa, fb) = (files(&a), files(&b));
    assert_eq!(
        fa.len(),
        3 * 4 + 5,
        "image_0/1, depth, challenge per frame + 5 text files"
    );
    assert_eq!(fa, fb, "two renders of the same sequence differ");
    // A different sequence differs.
    let other = Sequence::generate(
        SequenceId::new(Suite::Challenging, Split::Test, 2).unwrap(),
        Resolution::Qvga,
        Some(1),
    )
    .unwrap();
    let f = render::render_frame(&other, 0);
    let img0 = image::open(a.join("image_0/000000.png"))
        .unwrap()
        .to_luma8();
    assert_ne!(img0.as_raw(), &f.left.image);
    // The folder is a KITTI sequence our reader opens, with the written camera and poses.
    let ds = dataset::open(&format!("kitti:{}", a.display())).unwrap();
    assert_eq!(ds.len(), 3);
    let seq = Sequence::generate(id, Resolution::Qvga, Some(3)).unwrap();
    assert!((ds.camera().bf() - seq.camera.bf()).abs() < 1e-9);
    let gt = ds.ground_truth().unwrap();
    assert!(gt[0].1.trans.norm() < 1e-12);
    let rel = seq.motion.world_from_cam(0.0).inverse() * seq.motion.world_from_cam(0.2);
    assert!((gt[2].1.trans - rel.trans).norm() < 1e-9);
    let fr = ds.frame(1).unwrap();
    assert_eq!(fr.left.dimensions(), (320, 240));
    // Rendered on demand through the dataset interface: the same images and poses.
    let live = dataset::open("synth:challenging/train/2/qvga@3").unwrap();
    assert_eq!(live.frame(1).unwrap().left, fr.left);
    let (gl, gf) = (
        live.ground_truth_trajectory().unwrap(),
        ds.ground_truth_trajectory().unwrap(),
    );
    assert_eq!(gl.len(), gf.len());
    for (a, b) in gl.poses.iter().zip(&gf.poses) {
        assert!(
            (a.r - b.r).norm() < 1e-12 && (a.t - b.t).norm() < 1e-12,
            "poses.txt differs"
        );
    }
    let e = format!("{:#}", dataset::open("synth:clean/train/25").err().unwrap());
    assert!(e.contains("out of range"), "{e}");
    // The written depth and labels are the rendered ones (16-bit PNG, metres × 256).
    let f1 = render::render_frame(&seq, 1);
    assert_eq!(fr.left.as_raw(), &f1.left.image);
    assert_eq!(fr.right.as_raw(), &f1.right.image);
    let depth = image::open(a.join("depth/000001.png")).unwrap().to_luma16();
    let expect: Vec<u16> = f1
        .left
        .depth
        .iter()
        .map(|&d| synth::depth_to_u16(d))
        .collect();
    assert_eq!(depth.as_raw(), &expect);
    assert!(
        expect.iter().any(|&d| d > 0) && expect.contains(&0),
        "ground and sky"
    );
    let labels = image::open(a.join("challenge/000001.png"))
        .unwrap()
        .to_luma8();
    assert_eq!(labels.as_raw(), &f1.left.label);
    let _ = std::fs::remove_dir_all(&a);
    let _ = std::fs::remove_dir_all(&b);
}

#[test]
fn the_length_override_keeps_the_world() {
    let id = SequenceId::new(Suite::Clean, Split::Test, 1).unwrap();
    let full = Sequence::generate(id, Resolution::Qvga, None).unwrap();
    let short = Sequence::generate(id, Resolution::Qvga, Some(5)).unwrap();
    assert!(full.frames >= synth::MIN_FRAMES && full.frames <= synth::MAX_FRAMES);
    assert_eq!(
        render::render_frame(&full, 4).left.image,
        render::render_frame(&short, 4).left.image
    );
    assert!(SequenceId::new(Suite::Clean, Split::Test, 6).is_err());
    assert!(SequenceId::new(Suite::Clean, Split::Train, 19).is_ok());
}

/// Depth of the ground plane y = 0 through pixel (u, v), computed from the pose and intrinsics
/// only (independent of the renderer).
fn ground_depth(seq: &Sequence, i: usize, u: u32, v: u32) -> Option<f64> {
    let pose = seq.motion.world_from_cam(seq.frame_time(i));
    let c = &seq.camera;
    let dc = Vector3::new(
        (u as f64 - c.cx()) / c.fx(),
        (v as f64 - c.cy()) / c.fy(),
        1.0,
    );
    let dw = pose.rot.matrix() * dc;
    (dw.y < 0.0).then(|| -pose.trans.y / dw.y) // z-depth since dc.z = 1
}

#[test]
fn mask_pixels_have_the_depth_of_what_produced_them() {
    // Challenging/train/2 (car): dynamic, shadow, reflection; /1 (robot): glare, low texture,
    // repetitive texture too; /11 (robot): lens flare from the lamps; /18 (car): low texture.
    let mut count = [0usize; 8];
    for index in [2, 1, 11, 18] {
        let id = SequenceId::new(Suite::Challenging, Split::Train, index).unwrap();
        let seq = Sequence::generate(id, Resolution::Qvga, Some(300)).unwrap();
        for i in (0..300).step_by(30) {
            let f = render::render_frame(&seq, i);
            let w = f.left.width;
            for (k, &l) in f.left.label.iter().enumerate() {
                let (u, v) = (k as u32 % w, k as u32 / w);
                let depth = f.left.depth[k] as f64;
                count[l as usize] += 1;
                match l {
                    x if x == Label::Dynamic as u8 => {
                        let (hit, zc, cam, dyns) = probe_left(&seq, i, u, v);
                        let (t, _) = dynamic_distance(&cam, &dyns, u, v)
                            .expect("dynamic pixel's ray hits a dynamic object");
                        assert!(
                            matches!(hit.map(|h| h.what), Some(HitKind::Dynamic(_))),
                            "frame {i} ({u},{v})"
                        );
                        assert!(
                            ((t * zc) as f64 - depth).abs() < 1e-4 * depth.max(1.0),
                            "frame {i} ({u},{v}): {depth} vs {}",
                            t * zc
                        );
                    }
                    x if x == Label::Shadow as u8
                        || x == Label::Reflection as u8
                        || x == Label::Glare as u8 =>
                    {
                        let g = ground_depth(&seq, i, u, v)
                            .expect("floor label on a ray that misses the floor");
                        assert!(
                            (g - depth).abs() < 1e-3 * g,
                            "frame {i} ({u},{v}) label {l}: depth {depth} vs floor {g}"
                        );
                    }
                    x if x == Label::LowTexture as u8 || x == Label::Repetitive as u8 => {
                        let (hit, _, _, _) = probe_left(&seq, i, u, v);
                        let h = hit.expect("texture label on sky");
                        assert_eq!(h.label as u8, l);
                    }
                    _ => {}
                }
            }
        }
    }
    eprintln!("labelled pixels over 4 x 10 frames: {count:?}");
    for l in [
        Label::Dynamic,
        Label::Shadow,
        Label::Reflection,
        Label::Glare,
        Label::Flare,
        Label::LowTexture,
        Label::Repetitive,
    ] {
        assert!(
            count[l as usize] > 200,
            "too few {l:?} pixels ({}) to test",
            count[l as usize]
        );
    }
}

#[test]
fn clean_suite_has_no_challenge_pixels_and_rich_texture() {
    for index in [0, 1] {
        let id = SequenceId::new(Suite::Clean, Split::Train, index).unwrap();
        let seq = Sequence::generate(id, Resolution::Qvga, Some(60)).unwrap();
        let f = render::render_frame(&seq, 59);
        assert!(f.left.label.iter().all(|&l| l == 0));
        // Texture: the mean absolute horizontal gradient is well above the noise floor.
        let w = f.left.width as usize;
        let img = &f.left.image;
        let mut g = 0u64;
        for r in 0..f.left.height as usize {
            for c in 1..w {
                g += (img[r * w + c] as i32 - img[r * w + c - 1] as i32).unsigned_abs() as u64;
            }
        }
        let mean = g as f64 / (img.len() - f.left.height as usize) as f64;
        assert!(mean > 4.0, "sequence {index}: mean |dI/dx| = {mean}");
    }
}

/// Minimum corner score for the synthetic images (Shi–Tomasi, squared grey-level gradients).
const SYNTH_CORNER_MIN_SCORE: f64 = 1000.0;
/// Minimum ZNCC of an accepted match.
const SYNTH_MIN_ZNCC: f64 = 0.9;

fn gray(v: &render::View) -> image::GrayImage {
    image::GrayImage::from_raw(v.width, v.height, v.image.clone()).unwrap()
}

/// The images agree with the ground truth: a corner's stereo match lies at the disparity
/// f·b/z of its depth on the same row, and its match in the next frame lies where the
/// ground-truth motion and the depth put it. Also a trackability check: at least half the corners
/// are found again in the next frame by a rigid patch.
#[test]
fn images_agree_with_depth_calibration_and_poses() {
    for index in [0, 1] {
        let id = SequenceId::new(Suite::Clean, Split::Train, index).unwrap();
        let seq = Sequence::generate(id, Resolution::Qvga, Some(40)).unwrap();
        let k = 30;
        let (f0, f1) = (
            render::render_frame(&seq, k),
            render::render_frame(&seq, k + 1),
        );
        let (l0, r0, l1) = (gray(&f0.left), gray(&f0.right), gray(&f1.left));
        let cam = &seq.camera;
        let cam1_from_cam0 = f1.world_from_left.inverse() * f0.world_from_left;
        let (mut sx, mut sy, mut tx, mut ty) = (vec![], vec![], vec![], vec![]);
        let mut with_depth = 0;
        for (x, y) in matcher::corners(&l0, SYNTH_CORNER_MIN_SCORE) {
            let z = f0.left.depth[(y as u32 * f0.left.width + x as u32) as usize] as f64;
            if z <= 0.0 {
                continue;
            }
            with_depth += 1;
            let xr = x as f64 - cam.bf() / z;
            let xi = xr.round() as i32;
            if let Some((s, mx, my)) =
                matcher::best_match(&l0, &r0, x, y, xi - 3..=xi + 3, y - 2..=y + 2)
            {
                if s >= SYNTH_MIN_ZNCC {
                    sx.push(mx - xr);
                    sy.push(my - y as f64);
                }
            }
            let p0 = cam.unproject(&nalgebra::Vector2::new(x as f64, y as f64), z);
            let Some(uv) = cam.project(&cam1_from_cam0.act(&p0)) else {
                continue;
            };
            let (ui, vi) = (uv.x.round() as i32, uv.y.round() as i32);
            if let Some((s, mx, my)) =
                matcher::best_match(&l0, &l1, x, y, ui - 4..=ui + 4, vi - 4..=vi + 4)
            {
                if s >= SYNTH_MIN_ZNCC {
                    tx.push(mx - uv.x);
                    ty.push(my - uv.y);
                }
            }
        }
        let med = |v: &[f64]| matcher::median_abs(v);
        eprintln!(
            "clean/train/{index}: {with_depth} corners with depth; stereo {} matches, median |dx| {:.3} |dy| {:.3} px; next frame {} tracked, median |dx| {:.3} |dy| {:.3} px",
            sx.len(),
            med(&sx),
            med(&sy),
            tx.len(),
            med(&tx),
            med(&ty)
        );
        assert!(with_depth >= 100, "too few corners ({with_depth})");
        assert!(
            sx.len() * 10 >= with_depth * 7,
            "stereo matches {} of {with_depth}",
            sx.len()
        );
        // A rigid 11×11 patch at ZNCC ≥ 0.9 (perspective changes at 0.75 m/frame, occlusion edges).
        assert!(
            tx.len() * 2 >= with_depth,
            "tracked {} of {with_depth}",
            tx.len()
        );
        assert!(
            med(&sx) < 0.5 && med(&sy) < 0.5,
            "stereo disagrees with depth / calibration"
        );
        assert!(
            med(&tx) < 0.5 && med(&ty) < 0.5,
            "motion disagrees with poses / depth"
        );
    }
}
