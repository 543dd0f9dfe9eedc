//! End-to-end tests of the costmap model pipeline: reference ONNX → tract → calibration →
//! int8 blob → the core's inference, and the importer's errors.

use ivslam_core::cnn::Model;
use ivslam_host::model::{self, graph, quantize};
use std::path::{Path, PathBuf};
use std::process::Command;

fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn export(g: &graph::Graph) -> (Vec<u8>, Vec<u8>) {
    let onnx = g.to_onnx_bytes();
    let calib = model::reference_calibration_images(g.width, g.height);
    let r = model::calibrate(&onnx, g, &calib, &indicatif::ProgressBar::hidden()).unwrap();
    (onnx.clone(), quantize::quantize(g, &r).unwrap())
}

fn test_images(w: usize, h: usize) -> Vec<model::GreyImage> {
    [2020u64, 7, 99]
        .iter()
        .map(|&s| {
            let mut px = vec![0u8; w * h];
            ivslam_core::workload::test_pattern(&mut px, w, h, s);
            model::GreyImage {
                path: format!("seed{s}").into(),
                width: w,
                height: h,
                pixels: px,
            }
        })
        .collect()
}

#[test]
fn onnx_round_trip_keeps_the_graph() {
    let g = graph::reference(48, 64, 3);
    let back = graph::Graph::from_onnx(&graph::decode_onnx(&g.to_onnx_bytes()).unwrap()).unwrap();
    assert_eq!(back.nodes.len(), g.nodes.len());
    assert_eq!((back.height, back.width), (48, 64));
    for (a, b) in g.nodes.iter().zip(&back.nodes) {
        match (a, b) {
            (graph::Node::Conv(a), graph::Node::Conv(b)) => {
                assert_eq!(a.kind, b.kind);
                assert_eq!(a.act, b.act);
                assert_eq!(a.stride, b.stride);
                assert_eq!(a.input, b.input);
                assert_eq!(a.weights, b.weights);
                assert_eq!(a.bias, b.bias);
            }
            (graph::Node::Add { a, b }, graph::Node::Add { a: c, b: d }) => {
                assert_eq!((a, b), (c, d))
            }
            (graph::Node::Sigmoid { input: a }, graph::Node::Sigmoid { input: b }) => {
                assert_eq!(a, b)
            }
            _ => panic!("node kinds differ"),
        }
    }
}

#[test]
fn reference_networks_fit_their_presets() {
    for p in ivslam_core::preset::ALL {
        let g = graph::reference(p.height, p.width, 1);
        assert_eq!(
            g.output_hw(),
            (p.costmap_height, p.costmap_width),
            "{}",
            p.name
        );
        let (_, blob) = export(&g);
        let m = Model::parse_for(&blob, p).unwrap_or_else(|e| panic!("{}: {e}", p.name));
        assert_eq!(m.macs(), g.macs());
        if p.name == "qvga" {
            assert!(g.macs() <= 10_000_000, "qvga MACs {}", g.macs());
        }
        eprintln!(
            "{}: {} MACs, arena {} of {}",
            p.name,
            m.macs(),
            m.arena_bytes(),
            p.model_arena_bytes
        );
    }
}

/// The fast kernels (on x86-64 the AVX2 ones, with their larger row buffers at Vga and Kitti)
/// give the reference kernels' costmap bit for bit on every preset's reference network.
#[test]
fn fast_kernels_equal_reference_on_every_preset() {
    use ivslam_core::cnn::{Config, Kernels};
    for p in ivslam_core::preset::ALL {
        let g = graph::reference(p.height, p.width, 3);
        let (_, blob) = export(&g);
        let m = Model::parse_for(&blob, p).unwrap();
        let img = &test_images(p.width, p.height)[0];
        let view = ivslam_core::image::ImageView::packed(&img.pixels, p.width, p.height).unwrap();
        let mut arena = vec![0i8; m.arena_bytes()];
        let cells = p.costmap_width * p.costmap_height;
        let (mut fast, mut reference) = (vec![0u8; cells], vec![0u8; cells]);
        m.run_into(&view, &mut arena, &mut fast, &Config::default())
            .unwrap();
        let slow = Config {
            kernels: Kernels::Reference,
        };
        m.run_into(&view, &mut arena, &mut reference, &slow)
            .unwrap();
        assert_eq!(fast, reference, "{}", p.name);
        let (lo, hi) = fast
            .iter()
            .fold((255u8, 0u8), |(l, h), &v| (l.min(v), h.max(v)));
        assert!(hi > lo, "{}: constant costmap {lo}", p.name);
    }
}

#[test]
fn int8_tracks_tract_float() {
    let g = graph::reference(240, 320, 1);
    let (onnx, blob) = export(&g);
    let acc = model::verify(
        &onnx,
        &blob,
        &g,
        &test_images(320, 240),
        &indicatif::ProgressBar::hidden(),
    )
    .unwrap();
    assert_eq!(acc.cells, 3 * 40 * 30);
    assert!(acc.mean_abs <= 0.02, "mean abs error {}", acc.mean_abs);
    assert!(acc.max_abs <= 0.15, "max abs error {}", acc.max_abs);
    // And the float output is not constant (the test would be vacuous).
    let f = model::float::FloatModel::load(&onnx, 240, 320, None).unwrap();
    let out = &f.run(&test_images(320, 240)[0].pixels).unwrap()[0];
    assert_eq!(out.0, vec![1, 1, 30, 40]);
    let (lo, hi) = out
        .1
        .iter()
        .fold((1f32, 0f32), |(l, h), &v| (l.min(v), h.max(v)));
    assert!(hi - lo > 0.2, "float costs span only {lo}..{hi}");
}

/// The benchmark charges each of tract's plan nodes to a layer by the number in its name; every
/// layer of the reference network must show up, or its time would be charged to the wrong op.
#[test]
fn tract_profile_covers_every_layer() {
    let g = graph::reference(240, 320, 1);
    let f = model::float::FloatModel::load(&g.to_onnx_bytes(), 240, 320, None).unwrap();
    let input = f.input(&test_images(320, 240)[0].pixels).unwrap();
    let mut layers = Vec::new();
    let mut unnumbered = Vec::new();
    f.run_profiled(&input, &mut |name, t| {
        assert!(t >= 0.0);
        match model::float::layer_of_node(name) {
            Some(l) => layers.push(l),
            None => unnumbered.push(name.to_string()),
        }
    })
    .unwrap();
    layers.sort_unstable();
    layers.dedup();
    // Layers 1–19 are the convolutions and adds; 20 is the sigmoid, named `head`.
    assert_eq!(layers, (1..=19).collect::<Vec<_>>());
    assert!(unnumbered.iter().any(|n| n == "head"), "{unnumbered:?}");
    assert_eq!(model::float::layer_of_node("relu6_7.max"), Some(7));
    assert_eq!(model::float::layer_of_node("conv19.pad"), Some(19));
    assert_eq!(model::float::layer_of_node("head"), None);
}

#[test]
fn unsupported_ops_are_named() {
    let g = graph::reference(32, 32, 1);
    let bad = g.to_onnx_with(&[("Softmax", "my_softmax")]);
    let e = graph::Graph::from_onnx(&bad).unwrap_err().to_string();
    assert!(e.contains("my_softmax") && e.contains("Softmax"), "{e}");

    // Clip to something other than [0, 6].
    let mut m = g.to_onnx_with(&[]);
    let gr = m.graph.as_mut().unwrap();
    for t in gr.initializer.iter_mut().filter(|t| t.name == "six1") {
        t.raw_data = 4.0f32.to_le_bytes().to_vec();
    }
    let e = graph::Graph::from_onnx(&m).unwrap_err().to_string();
    assert!(e.contains("relu6_1") && e.contains("Clip"), "{e}");

    // A dilated conv.
    let mut m = g.to_onnx_with(&[]);
    let n = &mut m.graph.as_mut().unwrap().node[0];
    for a in n.attribute.iter_mut().filter(|a| a.name == "dilations") {
        a.ints = vec![2, 2];
    }
    let e = graph::Graph::from_onnx(&m).unwrap_err().to_string();
    assert!(e.contains("conv1") && e.contains("dilation"), "{e}");
}

fn ivslam() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ivslam"))
}

/// Runs `cmd`, requires it to succeed (its output in the message if not), returns its stdout.
fn run_ok(cmd: &mut Command) -> String {
    let out = cmd.output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

#[test]
fn cli_export_verify_and_costmap() {
    let dir = tempfile::tempdir().unwrap();
    let onnx = dir.path().join("ref.onnx");
    run_ok(
        ivslam()
            .args(["reference-model", "--preset", "qvga", "--out"])
            .arg(&onnx),
    );
    let calib = dir.path().join("calib");
    std::fs::create_dir(&calib).unwrap();
    for img in model::reference_calibration_images(320, 240).iter().take(3) {
        image::GrayImage::from_raw(320, 240, img.pixels.clone())
            .unwrap()
            .save(calib.join(format!("{}.png", img.pixels[0])))
            .unwrap();
    }
    let ivq = dir.path().join("ref.ivq");
    let stdout = run_ok(
        ivslam()
            .args([
                "export",
                "--preset",
                "qvga",
                "--max-mean-error",
                "0.02",
                "--onnx",
            ])
            .arg(&onnx)
            .arg("--calib")
            .arg(&calib)
            .arg("--verify")
            .arg(&calib)
            .arg("--out")
            .arg(&ivq),
    );
    assert!(stdout.contains("mean |error|"), "{stdout}");

    let text = costmap_grid_and_overlay(
        &ivq,
        &repo_root().join("tests/data/pattern_qvga.pgm"),
        &[],
        dir.path(),
    );
    // `--repeat`: the median time is printed, and repeated runs write the same grid.
    let csv3 = dir.path().join("c3.csv");
    let stdout = run_ok(
        ivslam()
            .args(["costmap", "--repeat", "3", "--model"])
            .arg(&ivq)
            .arg("--image")
            .arg(repo_root().join("tests/data/pattern_qvga.pgm"))
            .arg("--out")
            .arg(&csv3),
    );
    assert!(stdout.contains("median inference time"), "{stdout}");
    assert_eq!(std::fs::read_to_string(&csv3).unwrap(), text);

    // Errors: wrong preset (arena / size), unsupported op, wrong image size.
    let out = ivslam()
        .args(["export", "--preset", "kitti", "--onnx"])
        .arg(&onnx)
        .arg("--calib")
        .arg(&calib)
        .arg("--out")
        .arg(dir.path().join("x.ivq"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let bad = dir.path().join("bad.onnx");
    let m = graph::reference(240, 320, 1).to_onnx_with(&[("LRN", "norm7")]);
    std::fs::write(&bad, prost::Message::encode_to_vec(&m)).unwrap();
    let out = ivslam()
        .args(["export", "--onnx"])
        .arg(&bad)
        .arg("--calib")
        .arg(&calib)
        .arg("--out")
        .arg(dir.path().join("y.ivq"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("norm7") && err.contains("LRN"),
        "{err}"
    );
    let out = ivslam()
        .args(["costmap", "--model"])
        .arg(&ivq)
        .arg("--image")
        .arg(calib.join("nonexistent.png"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    // An image of another size is refused with both sizes and the way out; `--resize` scales
    // it to the model's input, and the grid and overlay come out at the model's size.
    let big = dir.path().join("big.png");
    image::GrayImage::from_fn(640, 360, |x, y| {
        image::Luma([((x * 7 + y * 3) % 256) as u8])
    })
    .save(&big)
    .unwrap();
    let out = ivslam()
        .args(["costmap", "--model"])
        .arg(&ivq)
        .arg("--image")
        .arg(&big)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success()
            && err.contains("640x360")
            && err.contains("320x240")
            && err.contains("--resize"),
        "{err}"
    );
    costmap_grid_and_overlay(&ivq, &big, &["--resize"], dir.path());
}

/// Runs `ivslam costmap` on `image` (with `extra` flags), writing `c.csv` and `c.png` in `dir`;
/// checks the grid is 40 × 30 `u8` values and the overlay 320 × 240, and returns the grid text.
fn costmap_grid_and_overlay(ivq: &Path, image: &Path, extra: &[&str], dir: &Path) -> String {
    let (csv, png) = (dir.join("c.csv"), dir.join("c.png"));
    run_ok(
        ivslam()
            .arg("costmap")
            .args(extra)
            .arg("--model")
            .arg(ivq)
            .arg("--image")
            .arg(image)
            .arg("--out")
            .arg(&csv)
            .arg("--png")
            .arg(&png),
    );
    let text = std::fs::read_to_string(&csv).unwrap();
    let rows: Vec<&str> = text.lines().collect();
    assert_eq!(rows.len(), 30);
    assert!(rows
        .iter()
        .all(|r| r.split(',').count() == 40 && r.split(',').all(|v| v.parse::<u8>().is_ok())));
    let pic = image::open(&png).unwrap();
    assert_eq!((pic.width(), pic.height()), (320, 240));
    text
}

/// The committed reference blob the workload report runs (`models/reference/qvga-seed1.ivq`)
/// is exactly what the exporter produces today (`IVSLAM_BLESS=1` rewrites it).
#[test]
fn committed_reference_blob_is_current() {
    let g = graph::reference(240, 320, 1);
    let (onnx, blob) = export(&g);
    let dir = repo_root().join("models/reference");
    let path = dir.join("qvga-seed1.ivq");
    if std::env::var("IVSLAM_BLESS").as_deref() == Ok("1") {
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(&path, &blob).unwrap();
        std::fs::write(dir.join("qvga-seed1.onnx"), &onnx).unwrap();
        return;
    }
    let committed =
        std::fs::read(&path).expect("models/reference/qvga-seed1.ivq (IVSLAM_BLESS=1 creates it)");
    assert!(
        committed == blob,
        "{} is stale; rerun with IVSLAM_BLESS=1",
        path.display()
    );
    assert_eq!(
        committed.as_slice(),
        ivslam_core::workload::REFERENCE_QVGA_MODEL
    );
}

/// The fuzz target's seed of the reference architecture itself
/// (`fuzz/seeds/model_blob/reference-64x48-mode3.bin`: mode byte 3, the two geometry bytes,
/// then the blob), so the fuzzer starts from every op the exported networks use at the channel
/// counts the AVX2 kernels take, at a size it runs (`IVSLAM_BLESS=1` rewrites it).
#[test]
fn fuzz_seed_of_the_reference_network_is_current() {
    let (h, w) = (48u8, 64u8);
    let g = graph::reference(usize::from(h), usize::from(w), 1);
    let (_, blob) = export(&g);
    let m = Model::parse(&blob).unwrap();
    assert_eq!((m.height(), m.width()), (u16::from(h), u16::from(w)));
    // The target's geometry bytes land on the header's one-byte varints.
    assert_eq!((blob[5], blob[6]), (h, w));
    let mut seed = vec![3u8, h, w];
    seed.extend_from_slice(&blob);
    let path = repo_root().join("fuzz/seeds/model_blob/reference-64x48-mode3.bin");
    if std::env::var("IVSLAM_BLESS").as_deref() == Ok("1") {
        std::fs::write(&path, &seed).unwrap();
    }
    let committed = std::fs::read(&path)
        .unwrap_or_else(|e| panic!("{}: {e} (IVSLAM_BLESS=1 creates it)", path.display()));
    assert!(
        committed == seed,
        "{} is stale; rerun with IVSLAM_BLESS=1",
        path.display()
    );
}
