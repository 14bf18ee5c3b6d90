//! PyTorch checkpoints in and out (`cbwloss::interop`), against the fixture PyTorch wrote:
//! `tests/fixtures/monodepth2/`, made by `bench/peer/monodepth2_layout.py make-fixture`
//! (monodepth2's key layout in PyTorch modules, seeded low-entropy weights, gzip-compressed;
//! PyTorch's disparities of image.png at scales 0-2; torchvision's key lists). No Python here.

use std::path::{Path, PathBuf};

use burn::tensor::{Tensor, TensorData};
use burn_store::ModuleSnapshot;
use cbwloss::{
    infer::read_image,
    interop::{self, monodepth2, sc_sfmlearner, TensorFile},
    io::NpyArray,
    models::{Backbone, DepthNet},
    train::{checkpoint, CbwModel},
};

use crate::common::{tol, Inner};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/monodepth2")
        .join(name)
}

/// Decompresses `NAME.gz` of the fixture into `dir/NAME`.
fn unpack(dir: &Path, name: &str) -> PathBuf {
    use std::io::Read;
    let gz = std::fs::File::open(fixture(&format!("{name}.gz"))).expect("fixture");
    let mut bytes = Vec::new();
    flate2::read::GzDecoder::new(gz)
        .read_to_end(&mut bytes)
        .expect("gunzip");
    let out = dir.join(name);
    std::fs::write(&out, bytes).expect("writes");
    out
}

/// DepthNet's sigmoid disparities of the fixture image, finest first.
fn disparities(net: &DepthNet<Inner>) -> Vec<NpyArray> {
    let img = read_image(&fixture("image.png")).expect("image");
    let x = Tensor::<Inner, 4>::from_data(
        TensorData::new(img.data.clone(), [1, 3, img.height, img.width]),
        &Default::default(),
    );
    net.forward(x)
        .disparities
        .into_iter()
        .map(|d| {
            let [_, _, h, w] = d.dims();
            NpyArray {
                shape: vec![h, w],
                data: cbwloss::host_values(d).expect("values"),
            }
        })
        .collect()
}

/// The largest relative difference, `|a - b| / |b|`.
fn max_rel(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| ((x - y).abs() / y.abs().max(1e-6)) as f64)
        .fold(0.0, f64::max)
}

fn assert_matches_pytorch(net: &DepthNet<Inner>) {
    let ours = disparities(net);
    assert_eq!(ours.len(), 3, "three scales");
    for (s, d) in ours.iter().enumerate() {
        let torch = NpyArray::read(&fixture(&format!("disp_{s}.npy"))).expect("expected");
        assert_eq!(d.shape, torch.shape, "scale {s}");
        let rel = max_rel(&d.data, &torch.data);
        assert!(
            rel < tol::PEER_DISPARITY_REL,
            "scale {s}: relative difference {rel:e} to PyTorch"
        );
    }
}

#[test]
fn the_fixture_is_small_and_pytorch_wrote_it() {
    let total: u64 = std::fs::read_dir(fixture(""))
        .expect("fixture dir")
        .map(|e| e.expect("entry").metadata().expect("meta").len())
        .sum();
    assert!(
        total < 1 << 20,
        "{total} bytes: keep the fixture under 1 MiB"
    );
    let tmp = tempfile::tempdir().expect("tempdir");
    let enc = TensorFile::read(&unpack(tmp.path(), "encoder.pth"), None).expect("reads");
    assert_eq!(enc.int("height"), Some(64));
    assert_eq!(enc.int("width"), Some(128));
    assert_eq!(
        enc.scalars.get("use_stereo"),
        Some(&interop::Scalar::Bool(false))
    );
    assert_eq!(enc.shape("encoder.conv1.weight"), Some(vec![64, 3, 7, 7]));
}

#[test]
fn monodepth2_weights_give_pytorchs_disparity() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (enc, dep) = (
        unpack(tmp.path(), "encoder.pth"),
        unpack(tmp.path(), "depth.pth"),
    );
    let (net, backbone, _, dropped) =
        monodepth2::read_depth_net::<Inner>(&enc, &dep, &Default::default()).expect("imports");
    assert_eq!(backbone, Backbone::Resnet18);
    assert!(
        dropped.iter().any(|d| d.starts_with("decoder.13.")),
        "{dropped:?}"
    );
    assert_matches_pytorch(&net);
}

#[test]
fn sc_sfmlearner_dispnet_gives_pytorchs_disparity() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let disp = unpack(tmp.path(), "dispnet_model_best.pth.tar");
    let (net, backbone, file, _) =
        sc_sfmlearner::read_depth_net::<Inner>(&disp, &Default::default()).expect("imports");
    assert_eq!(backbone, Backbone::Resnet18);
    assert_eq!(file.int("epoch"), Some(1), "the entry beside state_dict");
    assert_matches_pytorch(&net);
    // No size in the checkpoint: --size is asked for.
    let err = sc_sfmlearner::import::<Inner>(&disp, None, None, &tmp.path().join("r"), &dev())
        .expect_err("needs a size");
    assert!(err.to_string().contains("--size"), "{err}");
    let run = tmp.path().join("run");
    sc_sfmlearner::import::<Inner>(&disp, None, Some((64, 128)), &run, &dev()).expect("imports");
    let (config, _) = checkpoint::load_run::<Inner>(&run, &dev()).expect("loads");
    assert_eq!((config.data.height, config.data.width), (64, 128));
}

fn dev() -> burn::tensor::Device<Inner> {
    Default::default()
}

/// An imported run: the files, the run directory.
fn imported_run(dir: &Path) -> (PathBuf, PathBuf, PathBuf) {
    let (enc, dep) = (unpack(dir, "encoder.pth"), unpack(dir, "depth.pth"));
    let run = dir.join("run");
    let files = monodepth2::ImportFiles {
        encoder: &enc,
        depth: &dep,
        pose: None,
        size: None,
    };
    let summary = monodepth2::import::<Inner>(&files, &run, &dev()).expect("imports");
    assert!(summary.checkpoint.starts_with(&run));
    (enc, dep, run)
}

#[test]
fn an_imported_run_loads_like_a_trained_one_but_does_not_resume() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (enc, dep, run) = imported_run(tmp.path());
    let (config, model) = checkpoint::load_run::<Inner>(&run, &dev()).expect("loads");
    assert_eq!((config.data.height, config.data.width), (64, 128));
    assert_eq!(config.model.backbone, Backbone::Resnet18);
    assert_matches_pytorch(&model.depth);
    let record = interop::import_record(&run)
        .expect("reads")
        .expect("record");
    assert_eq!(record.source, "monodepth2");
    assert_eq!(record.files.len(), 2);
    let note = interop::untrained_camera(&run)
        .expect("reads")
        .expect("note");
    assert!(note.contains("untrained"), "{note}");
    // A model-only checkpoint: resuming is refused, naming why.
    let dir = checkpoint::latest(&run).expect("reads").expect("one");
    assert!(!dir.join("optimizer.mpk").exists());
    let optim =
        burn::optim::AdamWConfig::new().init::<crate::common::B, CbwModel<crate::common::B>>();
    let fresh = CbwModel::<crate::common::B>::init(&config, &Default::default());
    let Err(err) = checkpoint::load(&dir, fresh, optim, &Default::default()) else {
        panic!("resuming a model-only checkpoint must be refused");
    };
    assert!(err.to_string().contains("no optimizer state"), "{err}");
    // A second import into the same folder is refused; nothing is overwritten.
    let files = monodepth2::ImportFiles {
        encoder: &enc,
        depth: &dep,
        pose: None,
        size: None,
    };
    let err = monodepth2::import::<Inner>(&files, &run, &dev()).expect_err("refused");
    assert!(err.to_string().contains("already holds a run"), "{err}");
}

/// `(file, name, dtype, shape)` of one tensor of an export.
type KeyRow = (String, String, String, Vec<usize>);

/// The rows of a keys_resnetN.tsv.
fn torchvision_keys(layers: usize) -> Vec<KeyRow> {
    std::fs::read_to_string(fixture(&format!("keys_resnet{layers}.tsv")))
        .expect("key list")
        .lines()
        .map(|l| {
            let f: Vec<&str> = l.split('\t').collect();
            let shape = if f[3].is_empty() {
                Vec::new()
            } else {
                f[3].split('x').map(|d| d.parse().expect("dim")).collect()
            };
            (f[0].into(), f[1].into(), f[2].into(), shape)
        })
        .collect()
}

/// The rows of an export, with its encoder's metadata.
fn exported_keys(dir: &Path) -> (Vec<KeyRow>, std::collections::HashMap<String, String>) {
    let mut rows = Vec::new();
    let mut meta = Default::default();
    for file in ["encoder", "depth"] {
        let bytes = std::fs::read(dir.join(format!("{file}.safetensors"))).expect("exported");
        let st = safetensors::SafeTensors::deserialize(&bytes).expect("valid safetensors");
        for (name, view) in st.tensors() {
            rows.push((
                file.to_string(),
                name,
                format!("{:?}", view.dtype()),
                view.shape().to_vec(),
            ));
        }
        if file == "encoder" {
            let (_, m) = safetensors::SafeTensors::read_metadata(&bytes).expect("metadata");
            meta = m.metadata().clone().expect("has metadata");
        }
    }
    (rows, meta)
}

fn sorted<T: Ord>(mut v: Vec<T>) -> Vec<T> {
    v.sort();
    v
}

#[test]
fn export_has_torchvisions_names_and_reimports_to_the_same_depth() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (_, _, run) = imported_run(tmp.path());
    let out = tmp.path().join("export");
    let s = monodepth2::export::<Inner>(&run, &out, &dev()).expect("exports");
    assert_eq!(s.files.len(), 2);
    let (rows, meta) = exported_keys(&out);
    assert_eq!(sorted(rows), sorted(torchvision_keys(18)));
    assert_eq!(meta.get("height").map(String::as_str), Some("64"));
    assert_eq!(meta.get("width").map(String::as_str), Some("128"));
    assert_eq!(meta.get("backbone").map(String::as_str), Some("resnet18"));
    assert_eq!(meta.get("num_layers").map(String::as_str), Some("18"));
    // Back in: the same network, bit for bit.
    let (net, backbone, _, _) = monodepth2::read_depth_net::<Inner>(
        &out.join("encoder.safetensors"),
        &out.join("depth.safetensors"),
        &dev(),
    )
    .expect("re-imports");
    assert_eq!(backbone, Backbone::Resnet18);
    let (_, model) = checkpoint::load_run::<Inner>(&run, &dev()).expect("loads");
    let a = disparities(&model.depth);
    let b = disparities(&net);
    assert_eq!(a, b);
    assert_matches_pytorch(&net);
}

#[test]
fn a_resnet50_depth_net_exports_with_torchvisions_names_and_comes_back() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let run = tmp.path().join("rn50");
    let mut config = cbwloss::config::Config::default();
    config.data.height = 64;
    config.data.width = 64;
    config.model.backbone = Backbone::Resnet50;
    let config = config.resolve().expect("valid");
    let model = CbwModel::<Inner>::init_seeded(&config, &dev(), 5);
    std::fs::create_dir_all(&run).expect("dir");
    std::fs::write(run.join("config.toml"), config.to_toml()).expect("config");
    checkpoint::save_model_only(&run, &model, Default::default(), &config.to_toml())
        .expect("saves");
    let out = tmp.path().join("export");
    monodepth2::export::<Inner>(&run, &out, &dev()).expect("exports");
    let (rows, meta) = exported_keys(&out);
    assert_eq!(sorted(rows), sorted(torchvision_keys(50)));
    assert_eq!(meta.get("backbone").map(String::as_str), Some("resnet50"));
    let (net, backbone, _, _) = monodepth2::read_depth_net::<Inner>(
        &out.join("encoder.safetensors"),
        &out.join("depth.safetensors"),
        &dev(),
    )
    .expect("re-imports");
    assert_eq!(backbone, Backbone::Resnet50, "found from the shapes");
    let values = |m: &DepthNet<Inner>| {
        m.collect(None, None, false)
            .iter()
            .map(|s| {
                (
                    s.full_path(),
                    s.to_data().expect("data").to_vec::<f32>().expect("f32"),
                )
            })
            .collect::<Vec<_>>()
    };
    // Against the checkpoint: burn initialises parameters lazily, and the save's clone of
    // `model` drew its own values.
    let (_, saved) = checkpoint::load_run::<Inner>(&run, &dev()).expect("loads");
    let (a, b) = (values(&net), values(&saved.depth));
    assert_eq!(a.len(), b.len());
    let differ: Vec<&String> = a
        .iter()
        .zip(&b)
        .filter(|(x, y)| x != y)
        .map(|(x, _)| &x.0)
        .collect();
    assert!(
        differ.is_empty(),
        "{} tensors differ: {:?}",
        differ.len(),
        &differ[..differ.len().min(8)]
    );
}

/// A `.safetensors` file holding the given f32 tensors (zeros).
fn safetensors_file(path: &Path, tensors: &[(&str, Vec<usize>)]) {
    let data: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
        .iter()
        .map(|(n, s)| {
            (
                n.to_string(),
                s.clone(),
                vec![0u8; s.iter().product::<usize>() * 4],
            )
        })
        .collect();
    let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = data
        .iter()
        .map(|(n, s, b)| {
            (
                n.clone(),
                safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), b)
                    .expect("view"),
            )
        })
        .collect();
    std::fs::write(path, safetensors::serialize(views, None).expect("encodes")).expect("writes");
}

#[test]
fn bad_inputs_are_errors_that_name_the_file_and_what_is_wrong() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let t = tmp.path();
    let (enc, dep) = (unpack(t, "encoder.pth"), unpack(t, "depth.pth"));
    let (penc, pose) = (unpack(t, "pose_encoder.pth"), unpack(t, "pose.pth"));
    let import = |encoder: &Path, depth: &Path, pose: Option<(&Path, &Path)>| {
        let files = monodepth2::ImportFiles {
            encoder,
            depth,
            pose,
            size: None,
        };
        let out = t.join("never");
        let r = monodepth2::import::<Inner>(&files, &out, &dev());
        assert!(!out.exists(), "nothing is written on an error");
        r.expect_err("refused").to_string()
    };
    let expect = |msg: String, needles: &[&str]| {
        for n in needles {
            assert!(msg.contains(n), "`{n}` not in: {msg}");
        }
    };
    let missing = t.join("no-such-encoder.pth");
    expect(
        import(&missing, &dep, None),
        &["no-such-encoder.pth", "no such file"],
    );
    // The decoder given as the encoder: not an encoder, what is missing, and the fix.
    expect(
        import(&dep, &enc, None),
        &[
            "depth.pth",
            "not a monodepth2 encoder",
            "encoder.conv1.weight",
            "--depth",
        ],
    );
    expect(
        import(&enc, &enc, None),
        &[
            "not a monodepth2 depth decoder",
            "decoder.0.conv.conv.weight",
            "--encoder",
        ],
    );
    // The pose encoder given as the depth encoder: 6 input channels.
    expect(
        import(&penc, &dep, None),
        &["pose_encoder.pth", "6 input channels"],
    );
    // Bytes that are no checkpoint at all.
    let junk = t.join("junk.pth");
    std::fs::write(&junk, b"not a checkpoint").expect("writes");
    expect(
        import(&junk, &dep, None),
        &["junk.pth", "cannot read it as a PyTorch checkpoint"],
    );
    // The pose pair: refused, saying why, even with valid depth files.
    expect(
        import(&enc, &dep, Some((&penc, &pose))),
        &[
            "not imported",
            "frame pair",
            "axis-angle",
            "Euler",
            "--pose-encoder",
        ],
    );
    expect(
        import(&enc, &dep, Some((&t.join("none.pth"), &pose))),
        &["none.pth", "no such file"],
    );
    // A ResNet-34 (basic blocks [3, 4, 6, 3]) is named.
    let mut r34: Vec<(String, Vec<usize>)> =
        vec![("encoder.conv1.weight".into(), vec![64, 3, 7, 7])];
    for (l, n) in [(1, 3), (2, 4), (3, 6), (4, 3)] {
        for i in 0..n {
            r34.push((
                format!("encoder.layer{l}.{i}.conv1.weight"),
                vec![64, 64, 3, 3],
            ));
        }
    }
    let r34_path = t.join("r34.safetensors");
    let r34_refs: Vec<(&str, Vec<usize>)> =
        r34.iter().map(|(n, s)| (n.as_str(), s.clone())).collect();
    safetensors_file(&r34_path, &r34_refs);
    expect(
        import(&r34_path, &dep, None),
        &["r34.safetensors", "ResNet-34"],
    );
    // SC-SfMLearner: its pose network is refused; monodepth2's files are pointed elsewhere.
    let exp_pose = t.join("exp_pose.safetensors");
    safetensors_file(
        &exp_pose,
        &[("encoder.encoder.conv1.weight", vec![64, 6, 7, 7])],
    );
    let disp = unpack(t, "dispnet_model_best.pth.tar");
    let err = sc_sfmlearner::import::<Inner>(
        &disp,
        Some(&exp_pose),
        Some((64, 128)),
        &t.join("n"),
        &dev(),
    )
    .expect_err("refused")
    .to_string();
    expect(
        err,
        &[
            "exp_pose.safetensors",
            "not imported",
            "frame pair",
            "whole snippet",
        ],
    );
    // A zip-format checkpoint whose `byteorder` says big-endian is refused, naming the file
    // (the reader would take its storages as little-endian: garbage weights, exit 0).
    let big = t.join("big_endian.pth.tar");
    {
        use std::io::{Read, Write};
        let mut src = zip::ZipArchive::new(std::fs::File::open(&disp).expect("open"))
            .expect("the fixture is a zip-format checkpoint");
        let mut out = zip::ZipWriter::new(std::fs::File::create(&big).expect("create"));
        let stored = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Stored);
        let mut prefix = String::new();
        for i in 0..src.len() {
            let mut entry = src.by_index(i).expect("entry");
            let name = entry.name().to_string();
            prefix = name.split('/').next().unwrap_or("archive").to_string();
            if name.ends_with("/byteorder") {
                continue;
            }
            let mut bytes = Vec::new();
            entry.read_to_end(&mut bytes).expect("read");
            out.start_file(name, stored).expect("start");
            out.write_all(&bytes).expect("write");
        }
        out.start_file(format!("{prefix}/byteorder"), stored)
            .expect("start");
        out.write_all(b"big").expect("write");
        out.finish().expect("finish");
    }
    let err = sc_sfmlearner::read_depth_net::<Inner>(&big, &dev())
        .expect_err("big-endian")
        .to_string();
    expect(err, &["big_endian.pth.tar", "\"big\"-endian"]);
    let err = sc_sfmlearner::read_depth_net::<Inner>(&enc, &dev())
        .expect_err("refused")
        .to_string();
    expect(
        err,
        &[
            "encoder.pth",
            "not an SC-SfMLearner DispResNet",
            "cbw import monodepth2",
        ],
    );
    let dispnets = t.join("dispnets.safetensors");
    safetensors_file(
        &dispnets,
        &[
            ("conv1.0.weight", vec![32, 3, 7, 7]),
            ("predict_disp1.weight", vec![1, 32, 3, 3]),
        ],
    );
    let err = sc_sfmlearner::read_depth_net::<Inner>(&dispnets, &dev())
        .expect_err("refused")
        .to_string();
    expect(err, &["DispNetS", "not cbw's DepthNet"]);
}

#[test]
fn every_depth_net_tensor_has_a_distinct_monodepth2_name() {
    for backbone in [Backbone::Resnet18, Backbone::Resnet50] {
        let net = cbwloss::models::DepthNetConfig { backbone }.init::<Inner>(&dev());
        let names: Vec<String> = net
            .collect(None, None, false)
            .iter()
            .map(|s| monodepth2::torch_name(&s.full_path()).expect("named"))
            .collect();
        let unique: std::collections::BTreeSet<&String> = names.iter().collect();
        assert_eq!(unique.len(), names.len(), "{backbone:?}");
    }
    assert_eq!(
        monodepth2::torch_name("encoder.layer2.0.downsample.bn.gamma").as_deref(),
        Some("encoder.layer2.0.downsample.1.weight")
    );
    assert_eq!(
        monodepth2::torch_name("decoder.up1.2.conv.bias").as_deref(),
        Some("decoder.5.conv.conv.bias")
    );
    assert_eq!(
        monodepth2::torch_name("decoder.heads.2.conv.weight").as_deref(),
        Some("decoder.12.conv.weight")
    );
    assert_eq!(monodepth2::torch_name("camera.pred.weight"), None);
}
