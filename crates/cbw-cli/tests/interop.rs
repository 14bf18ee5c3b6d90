//! `cbw import` and `cbw export` through the binary, on the PyTorch-written fixture of
//! `crates/cbwloss/tests/fixtures/monodepth2/` (see `bench/peer/monodepth2_layout.py`): the
//! imported run gives PyTorch's disparity through `cbw infer`, works with `cbw eval depth` and
//! `cbw explain`, is refused by the pose commands; its export imports back to the same depth;
//! bad inputs fail naming the file.

use std::{
    io::Read,
    path::{Path, PathBuf},
};

mod kit;
use kit::{cbw, read_f32_npy, stderr};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../cbwloss/tests/fixtures/monodepth2")
        .join(name)
}

fn unpack(dir: &Path, name: &str) -> PathBuf {
    let gz = std::fs::File::open(fixture(&format!("{name}.gz"))).expect("fixture");
    let mut bytes = Vec::new();
    flate2::read::GzDecoder::new(gz)
        .read_to_end(&mut bytes)
        .expect("gunzip");
    let out = dir.join(name);
    std::fs::write(&out, bytes).expect("writes");
    out
}

/// The values of a little-endian float32 `.npy` (what `cbw infer --outputs npy` writes).
fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// `cbw infer depth --outputs npy` of the fixture image: the depth map.
fn infer_depth(run: &Path, out: &Path) -> Vec<f32> {
    let o = cbw(&[
        "infer",
        "depth",
        "--checkpoint",
        s(run),
        s(&fixture("image.png")),
        "--out",
        s(out),
        "--outputs",
        "npy",
    ]);
    assert!(o.status.success(), "infer failed: {}", stderr(&o));
    read_f32_npy(&out.join("image.npy"))
}

#[test]
fn import_infer_export_and_back_against_pytorch() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let t = tmp.path();
    let (enc, dep) = (unpack(t, "encoder.pth"), unpack(t, "depth.pth"));
    let run = t.join("run");
    let o = cbw(&[
        "import",
        "monodepth2",
        "--encoder",
        s(&enc),
        "--depth",
        s(&dep),
        "--out",
        s(&run),
    ]);
    assert!(o.status.success(), "import failed: {}", stderr(&o));
    for f in ["config.toml", "import.json", "checkpoints/latest"] {
        assert!(run.join(f).exists(), "{f}");
    }
    // cbw's depth 1 / (10 s + 0.01) back to the sigmoid disparity s, against PyTorch's.
    let depth = infer_depth(&run, &t.join("infer"));
    let torch = read_f32_npy(&fixture("disp_0.npy"));
    assert_eq!(depth.len(), torch.len());
    let rel = depth
        .iter()
        .zip(&torch)
        .map(|(d, p)| (((1.0 / d - 0.01) / 10.0 - p) / p).abs())
        .fold(0.0f32, f32::max);
    assert!(rel < 1e-4, "relative difference {rel:e} to PyTorch");

    // Export, then import the export: the same depth, bit for bit.
    let export = t.join("export");
    let o = cbw(&[
        "export",
        "--checkpoint",
        s(&run),
        "--out",
        s(&export),
        "--format",
        "safetensors",
    ]);
    assert!(o.status.success(), "export failed: {}", stderr(&o));
    let back = t.join("back");
    let o = cbw(&[
        "import",
        "monodepth2",
        "--encoder",
        s(&export.join("encoder.safetensors")),
        "--depth",
        s(&export.join("depth.safetensors")),
        "--out",
        s(&back),
    ]);
    assert!(o.status.success(), "re-import failed: {}", stderr(&o));
    assert_eq!(infer_depth(&back, &t.join("infer_back")), depth);

    // ONNX: the imported weights as initialisers, the run's size in the input and metadata
    // (onnxruntime's numbers are checked by .ci/run); --all-scales belongs to it alone.
    let o = cbw(&[
        "export",
        "--format",
        "onnx",
        "--checkpoint",
        s(&run),
        "--out",
        s(&t.join("onnx")),
    ]);
    assert!(
        o.status.success(),
        "export --format onnx failed: {}",
        stderr(&o)
    );
    // The imported CameraNet is untrained: not exported, saying why.
    assert!(!t.join("onnx/camera_net.onnx").exists());
    assert!(
        stderr(&o).contains("CameraNet not exported"),
        "{}",
        stderr(&o)
    );
    for f in ["image.npy", "depth.npy"] {
        assert!(t.join("onnx/check").join(f).exists(), "{f}");
    }
    let model = cbwloss::interop::onnx::read_model(&t.join("onnx/depth_net.onnx")).expect("ONNX");
    let graph = model.graph.expect("graph");
    assert!(graph
        .initializer
        .iter()
        .any(|i| i.name.as_deref() == Some("encoder.layer4.1.bn2.running_var")));
    let outputs: Vec<String> = graph.output.iter().filter_map(|o| o.name.clone()).collect();
    assert_eq!(outputs, ["depth"]);
    assert!(model
        .metadata_props
        .iter()
        .any(|p| p.key.as_deref() == Some("cbw.height") && p.value.as_deref() == Some("64")));
    let o = cbw(&[
        "export",
        "--all-scales",
        "--checkpoint",
        s(&run),
        "--out",
        s(&t.join("st")),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("--format onnx"), "{}", stderr(&o));
    assert!(!t.join("st").exists());

    // The other commands that take a run: depth evaluation and explain run; the pose
    // commands refuse the untrained CameraNet, saying why.
    let world = t.join("world");
    let o = cbw(&[
        "synth",
        "--out",
        s(&world),
        "--sequences",
        "1",
        "--frames",
        "4",
        "--size",
        "64x128",
    ]);
    assert!(o.status.success(), "synth failed: {}", stderr(&o));
    // Scored like a trained run; the re-imported export (the same weights) scores the same.
    let eval_depth = |checkpoint: &Path| -> String {
        let o = cbw(&[
            "eval",
            "depth",
            "--checkpoint",
            s(checkpoint),
            "--data",
            s(&world),
            "--protocol",
            "synthetic",
        ]);
        assert!(o.status.success(), "eval depth failed: {}", stderr(&o));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let scores = eval_depth(&run);
    assert!(scores.contains("AbsRel"), "{scores}");
    assert_eq!(eval_depth(&back), scores);
    let seq = world.join("test/seq_000");
    let o = cbw(&[
        "explain",
        "--checkpoint",
        s(&run),
        "--data",
        s(&seq),
        "--frame",
        "1",
        "--out",
        s(&t.join("explain")),
    ]);
    assert!(o.status.success(), "explain failed: {}", stderr(&o));
    assert!(stderr(&o).contains("untrained"), "{}", stderr(&o));
    let composite = image::open(t.join("explain/composite.png")).expect("a picture");
    assert!(composite.width() >= 128 && composite.height() >= 64);
    let o = cbw(&[
        "infer",
        "pose",
        "--checkpoint",
        s(&run),
        "--frames",
        s(&seq.join("image")),
        "--out",
        s(&t.join("pose")),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("CameraNet is untrained"),
        "{}",
        stderr(&o)
    );
    assert!(!t.join("pose").exists());
    let o = cbw(&["eval", "pose", "--checkpoint", s(&run), "--data", s(&seq)]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("CameraNet is untrained"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn import_refuses_missing_foreign_and_unmappable_files() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let t = tmp.path();
    let (enc, dep) = (unpack(t, "encoder.pth"), unpack(t, "depth.pth"));
    let (penc, pose) = (unpack(t, "pose_encoder.pth"), unpack(t, "pose.pth"));
    let out = t.join("run");
    let import = |extra: &[&str]| {
        let mut args = vec!["import", "monodepth2", "--out", s(&out)];
        args.extend_from_slice(extra);
        let o = cbw(&args);
        assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
        assert!(!out.exists(), "nothing written");
        stderr(&o)
    };
    let missing = t.join("missing.pth");
    let e = import(&["--encoder", s(&missing), "--depth", s(&dep)]);
    assert!(
        e.contains("missing.pth") && e.contains("no such file"),
        "{e}"
    );
    let e = import(&["--encoder", s(&dep), "--depth", s(&enc)]);
    assert!(
        e.contains("depth.pth")
            && e.contains("not a monodepth2 encoder")
            && e.contains("encoder.conv1.weight"),
        "{e}"
    );
    let e = import(&[
        "--encoder",
        s(&enc),
        "--depth",
        s(&dep),
        "--pose-encoder",
        s(&penc),
        "--pose",
        s(&pose),
    ]);
    assert!(
        e.contains("not imported") && e.contains("frame pair") && e.contains("Euler"),
        "{e}"
    );
    // --pose-encoder alone is a usage error.
    let o = cbw(&[
        "import",
        "monodepth2",
        "--encoder",
        s(&enc),
        "--depth",
        s(&dep),
        "--pose-encoder",
        s(&penc),
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    // A size DepthNet cannot take.
    let e = import(&["--encoder", s(&enc), "--depth", s(&dep), "--size", "60x100"]);
    assert!(e.contains("multiples of 32"), "{e}");
    // A legacy decoder cut short (the probe's cut at byte 5585: no tensor data left, which
    // burn-store's reader filled with zeros) and one whose first storage claims 2^40
    // elements (an abort allocating 4 TiB): refused, naming the file.
    let bytes = std::fs::read(&dep).expect("depth.pth");
    let cut = t.join("cut_depth.pth");
    std::fs::write(&cut, &bytes[..5585]).expect("writes");
    let e = import(&["--encoder", s(&enc), "--depth", s(&cut)]);
    assert!(
        e.contains("cut_depth.pth") && e.contains("legacy format"),
        "{e}"
    );
    let mut huge = bytes.clone();
    huge[5585..5593].copy_from_slice(&(1i64 << 40).to_le_bytes());
    let huge_path = t.join("huge_depth.pth");
    std::fs::write(&huge_path, &huge).expect("writes");
    let e = import(&["--encoder", s(&enc), "--depth", s(&huge_path)]);
    assert!(
        e.contains("huge_depth.pth") && e.contains("1099511627776 elements"),
        "{e}"
    );
}
