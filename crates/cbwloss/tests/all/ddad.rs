//! DDAD in its DGP layout, on a tiny dataset the tests write themselves: two scenes (train,
//! val) of five samples, two cameras and a lidar, calibration with non-trivial extrinsics.
//! The reader's snippets, intrinsics at the training size, the lidar ground truth at a
//! hand-computed pixel and depth (through the extrinsics and through the ego-poses), both
//! proto3 JSON spellings, `.npz` point clouds, the real calibration numbers of DDAD's rig, and
//! an error naming the file for every malformed one.

use std::path::{Path, PathBuf};

use cbwloss::{
    data::{
        check::{check, CheckOptions},
        datasets::{self, DatasetKind, OpenOptions},
        ddad::{self, Calibration, CameraSample, DatasetIndex, DdadSplit, LidarProjection},
        image_io, SnippetDataset,
    },
    geometry::Se3,
    io::NpyArray,
};
use serde_json::{json, Value};

use crate::common::tol;

const H: usize = 48;
const W: usize = 64;
const SAMPLES: usize = 5;

/// CAMERA_01: fx, fy, cx, cy at 48 x 64.
const K01: [f64; 4] = [64.0, 60.0, 32.0, 24.0];
/// CAMERA_05 (looking left).
const K05: [f64; 4] = [40.0, 40.0, 31.5, 23.5];
/// CAMERA_01 -> vehicle: DDAD's front-camera rotation (camera z forward = vehicle x, camera x
/// right = vehicle -y, camera y down = vehicle -z), 1.5 m ahead, 0.2 m left, 1.4 m up.
const EXT01: ([f64; 4], [f64; 3]) = ([0.5, -0.5, 0.5, -0.5], [1.5, 0.2, 1.4]);
/// CAMERA_05 -> vehicle: CAMERA_01's rotation turned 90° left about the vehicle's z.
const EXT05: ([f64; 4], [f64; 3]) = (
    [
        std::f64::consts::FRAC_1_SQRT_2,
        -std::f64::consts::FRAC_1_SQRT_2,
        0.0,
        0.0,
    ],
    [1.0, 0.5, 1.4],
);
/// LIDAR -> vehicle: turned 90° left (qw = qz = √½), 1.8 m up.
const EXT_LIDAR: ([f64; 4], [f64; 3]) = (
    [
        std::f64::consts::FRAC_1_SQRT_2,
        0.0,
        0.0,
        std::f64::consts::FRAC_1_SQRT_2,
    ],
    [0.0, 0.0, 1.8],
);

/// The lidar points of every sample, in the lidar's frame. By hand, through the extrinsics:
/// P_FAR  -> vehicle (18.5, 3.8, 1.6) -> CAMERA_01 (-3.6, -0.2, 17.0): pixel (23, 18), 17 m
/// P_NEAR -> vehicle (10.0, 2.0, 1.5) -> CAMERA_01 (-1.8, -0.1, 8.5):
///           u = 64·(-1.8/8.5) + 32 = 18.447, v = 60·(-0.1/8.5) + 24 = 23.294: pixel (23, 18), 8.5 m
/// P_BEHIND -> CAMERA_01 (0, 0, -5): behind the camera, dropped
/// P_OUTSIDE -> CAMERA_01 (10, 0, 5): u = 160, outside, dropped
/// P_FAR comes first, so the nearest point is kept, not the last written.
const P_FAR: [f64; 3] = [3.8, -18.5, -0.2];
const P_NEAR: [f64; 3] = [2.0, -10.0, -0.3];
const P_BEHIND: [f64; 3] = [0.2, 3.5, -0.4];
const P_OUTSIDE: [f64; 3] = [-9.8, -6.5, -0.4];

/// How the JSON is spelled.
#[derive(Clone, Copy, PartialEq)]
enum Style {
    /// As DGP writes it: the `.proto` field names, numbers as numbers.
    ProtoNames,
    /// lowerCamelCase names, numbers as strings, default values omitted.
    Camel,
}

/// The tiny dataset's options.
#[derive(Clone, Copy)]
struct Spec {
    style: Style,
    /// Give every datum an ego-pose: the vehicle at x = 5 m when the lidar scans and at
    /// x = 5.5 m when the cameras expose (it moved 0.5 m forward in between).
    poses: bool,
}

const PLAIN: Spec = Spec {
    style: Style::ProtoNames,
    poses: false,
};

fn pose_json(style: Style, q: [f64; 4], t: [f64; 3]) -> Value {
    let num = |v: f64| match style {
        Style::ProtoNames => json!(v),
        Style::Camel => json!(v.to_string()),
    };
    let mut rotation = serde_json::Map::new();
    let mut translation = serde_json::Map::new();
    for (k, v) in ["qw", "qx", "qy", "qz"].iter().zip(q) {
        if style == Style::ProtoNames || v != 0.0 {
            rotation.insert(k.to_string(), num(v));
        }
    }
    for (k, v) in ["x", "y", "z"].iter().zip(t) {
        if style == Style::ProtoNames || v != 0.0 {
            translation.insert(k.to_string(), num(v));
        }
    }
    json!({"rotation": rotation, "translation": translation})
}

/// A textured frame that changes with `i` (so frames are not static).
fn write_frame(path: &Path, i: usize) {
    let mut rgb = Vec::with_capacity(H * W * 3);
    for y in 0..H {
        for x in 0..W {
            let v = ((x + 7 * i) / 8 + y / 8) % 2;
            rgb.extend([
                (40 + 150 * v) as u8,
                ((x * 3 + i * 11) % 256) as u8,
                (y % 256) as u8,
            ]);
        }
    }
    std::fs::create_dir_all(path.parent().expect("parent")).expect("mkdir");
    image_io::write_rgb8(path, H, W, &rgb).expect("png");
}

/// `.npy` bytes of little-endian float64 values (DDAD's point clouds are float64).
fn npy_f64(shape: &[usize], data: &[f64]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape = if dims.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    let mut header = format!("{{'descr': '<f8', 'fortran_order': False, 'shape': {shape}, }}");
    let total = 10 + header.len() + 1;
    header.push_str(&" ".repeat((64 - total % 64) % 64));
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// Writes an `.npz` holding `members` (`("data.npy", bytes)`), deflated as
/// `np.savez_compressed` does, or stored as `np.savez`.
fn write_npz(path: &Path, members: &[(&str, Vec<u8>)], deflate: bool) {
    use std::io::Write;
    std::fs::create_dir_all(path.parent().expect("parent")).expect("mkdir");
    let mut z = zip::ZipWriter::new(std::fs::File::create(path).expect("npz"));
    let method = if deflate {
        zip::CompressionMethod::Deflated
    } else {
        zip::CompressionMethod::Stored
    };
    for (name, bytes) in members {
        z.start_file(
            *name,
            zip::write::SimpleFileOptions::default().compression_method(method),
        )
        .expect("member");
        z.write_all(bytes).expect("write");
    }
    z.finish().expect("finish");
}

/// The lidar points as DDAD stores them: N x 4 float64, x y z intensity.
fn write_cloud(path: &Path) {
    let pts = [P_FAR, P_NEAR, P_BEHIND, P_OUTSIDE];
    let data: Vec<f64> = pts.iter().flat_map(|p| [p[0], p[1], p[2], 0.5]).collect();
    write_npz(path, &[("data.npy", npy_f64(&[4, 4], &data))], true);
}

fn calibration_json(style: Style) -> Value {
    let intr = |k: [f64; 4]| match style {
        Style::ProtoNames => json!({"fx": k[0], "fy": k[1], "cx": k[2], "cy": k[3], "skew": 0.0}),
        Style::Camel => json!({"fx": k[0].to_string(), "fy": k[1], "cx": k[2], "cy": k[3]}),
    };
    let lidar_intr = match style {
        Style::ProtoNames => json!({"fx": 0.0, "fy": 0.0, "cx": 0.0, "cy": 0.0, "skew": 0.0}),
        Style::Camel => json!({}),
    };
    json!({
        "names": ["LIDAR", "CAMERA_01", "CAMERA_05"],
        "intrinsics": [lidar_intr, intr(K01), intr(K05)],
        "extrinsics": [
            pose_json(style, EXT_LIDAR.0, EXT_LIDAR.1),
            pose_json(style, EXT01.0, EXT01.1),
            pose_json(style, EXT05.0, EXT05.1),
        ],
    })
}

/// Writes one scene folder `ROOT/NAME/` with five samples; returns its scene file (relative
/// to ROOT).
fn write_scene(root: &Path, name: &str, spec: Spec) -> String {
    let dir = root.join(name);
    let style = spec.style;
    let calib_key = format!("calib{name}");
    let calib_path = dir.join("calibration").join(format!("{calib_key}.json"));
    std::fs::create_dir_all(calib_path.parent().expect("parent")).expect("mkdir");
    std::fs::write(
        &calib_path,
        serde_json::to_string_pretty(&calibration_json(style)).expect("json"),
    )
    .expect("calibration");
    let mut data = Vec::new();
    let mut samples = Vec::new();
    for i in 0..SAMPLES {
        let ts = 1_000_000 + 100_000 * i as u64;
        let stamp = format!("2020-01-01T00:00:0{i}.000000Z");
        let mut keys = Vec::new();
        for (sensor, ext) in [
            ("LIDAR", EXT_LIDAR),
            ("CAMERA_01", EXT01),
            ("CAMERA_05", EXT05),
        ] {
            let key = format!("{name}-{sensor}-{i}");
            let is_lidar = sensor == "LIDAR";
            // pose_WS = V(t)·ext with V a pure translation: the rotation is the extrinsic's.
            let vehicle_x = if is_lidar { 5.0 } else { 5.5 };
            let pose = pose_json(style, ext.0, [ext.1[0] + vehicle_x, ext.1[1], ext.1[2]]);
            let mut value = if is_lidar {
                let file = format!("point_cloud/LIDAR/{ts}.npz");
                write_cloud(&dir.join(&file));
                json!({"filename": file, "point_format": ["X", "Y", "Z", "INTENSITY"]})
            } else {
                let file = format!("rgb/{sensor}/{ts}.png");
                write_frame(
                    &dir.join(&file),
                    i + if sensor == "CAMERA_05" { 3 } else { 0 },
                );
                match style {
                    Style::ProtoNames => {
                        json!({"filename": file, "height": H, "width": W, "channels": 3})
                    }
                    Style::Camel => json!({"filename": file, "height": H.to_string(),
                                           "width": W.to_string()}),
                }
            };
            if spec.poses {
                value["pose"] = pose;
            }
            let datum = if is_lidar {
                match style {
                    Style::ProtoNames => json!({"point_cloud": value}),
                    Style::Camel => {
                        value["pointFormat"] = value["point_format"].take();
                        value
                            .as_object_mut()
                            .expect("object")
                            .remove("point_format");
                        json!({"pointCloud": value})
                    }
                }
            } else {
                json!({"image": value})
            };
            let index = match style {
                Style::ProtoNames => json!("0"),
                Style::Camel => json!(null),
            };
            data.push(json!({
                "id": {"log": "", "name": sensor, "timestamp": stamp, "index": index},
                "key": key,
                "datum": datum,
            }));
            keys.push(key);
        }
        samples.push(match style {
            Style::ProtoNames => json!({
                "id": {"index": "0", "log": "", "name": "", "timestamp": stamp},
                "datum_keys": keys,
                "calibration_key": calib_key,
                "metadata": {},
            }),
            Style::Camel => json!({
                "id": {"timestamp": stamp},
                "datumKeys": keys,
                "calibrationKey": calib_key,
            }),
        });
    }
    let scene = json!({"name": name, "samples": samples, "data": data});
    let file = format!("{name}/scene_{name}abc.json");
    std::fs::write(
        root.join(&file),
        serde_json::to_string_pretty(&scene).expect("json"),
    )
    .expect("scene");
    file
}

/// `ROOT/ddad.json` with scene 000000 in train and 000001 in val.
fn write_dataset(root: &Path, spec: Spec) {
    let train = write_scene(root, "000000", spec);
    let val = write_scene(root, "000001", spec);
    let key = match spec.style {
        Style::ProtoNames => "scene_splits",
        Style::Camel => "sceneSplits",
    };
    let index = json!({
        "metadata": {"name": "tiny DDAD", "version": "1", "origin": "INTERNAL"},
        key: {"0": {"filenames": [train]}, "1": {"filenames": [val]}},
    });
    std::fs::write(
        root.join(ddad::INDEX_FILE),
        serde_json::to_string_pretty(&index).expect("json"),
    )
    .expect("index");
}

fn tiny(spec: Spec) -> tempfile::TempDir {
    let tmp = tempfile::tempdir().expect("tempdir");
    write_dataset(tmp.path(), spec);
    tmp
}

fn keep_all() -> OpenOptions {
    OpenOptions {
        static_threshold: 0.0,
        ..OpenOptions::default()
    }
}

fn scene_file(root: &Path, name: &str) -> PathBuf {
    root.join(name).join(format!("scene_{name}abc.json"))
}

fn calib_file(root: &Path, name: &str) -> PathBuf {
    root.join(name)
        .join("calibration")
        .join(format!("calib{name}.json"))
}

/// The one pixel that holds depth, as `(row, column, depth)`; panics unless there is one.
fn single_hit(map: &[f32]) -> (usize, usize, f32) {
    let hits: Vec<(usize, f32)> = map
        .iter()
        .enumerate()
        .filter(|(_, d)| **d > 0.0)
        .map(|(i, d)| (i, *d))
        .collect();
    assert_eq!(hits.len(), 1, "one pixel with depth, got {hits:?}");
    (hits[0].0 / W, hits[0].0 % W, hits[0].1)
}

#[test]
fn the_reader_lists_the_snippets_of_the_chosen_camera_in_time_order() {
    let tmp = tiny(PLAIN);
    let root = tmp.path();
    let splits = datasets::open(DatasetKind::Ddad, root, &keep_all()).expect("opens");
    assert_eq!(
        (splits.train.len(), splits.val.len(), splits.test.len()),
        (1, 1, 0)
    );
    let train = &splits.train[0];
    assert_eq!(train.size, (H, W));
    let names: Vec<String> = train
        .frames
        .iter()
        .map(|f| {
            f.strip_prefix(root)
                .expect("under root")
                .display()
                .to_string()
        })
        .collect();
    let want: Vec<String> = (0..SAMPLES)
        .map(|i| format!("000000/rgb/CAMERA_01/{}.png", 1_000_000 + 100_000 * i))
        .collect();
    assert_eq!(names, want);
    let k = train.intrinsics;
    assert_eq!([k.fx, k.fy, k.cx, k.cy], K01);
    assert!(train.poses.is_none(), "no ego-poses in this scene");
    // Snippets are consecutive samples of one scene: 5 samples give 3 three-frame snippets.
    let ds = SnippetDataset::new(splits.train.clone(), 3, 32, 96).expect("snippets");
    assert_eq!(ds.len(), 3);
    let ds5 = SnippetDataset::new(splits.train, 5, 32, 96).expect("snippets");
    assert_eq!(ds5.len(), 1);

    // --camera picks the other camera, with its own intrinsics.
    let opts = OpenOptions {
        camera: "camera_05".into(),
        ..keep_all()
    };
    let splits = datasets::open(DatasetKind::Ddad, root, &opts).expect("opens");
    assert!(splits.val[0].frames[0].starts_with(root.join("000001/rgb/CAMERA_05")));
    let k = splits.val[0].intrinsics;
    assert_eq!([k.fx, k.fy, k.cx, k.cy], K05);

    // The root may be the index itself or the folder above `ddad_train_val/`.
    let above = tempfile::tempdir().expect("tempdir");
    let nested = above.path().join(ddad::TRAIN_VAL_DIR);
    write_dataset(&nested, PLAIN);
    for r in [root.join(ddad::INDEX_FILE), above.path().to_path_buf()] {
        let s = datasets::open(DatasetKind::Ddad, &r, &keep_all()).expect("opens");
        assert_eq!(s.train[0].frames.len(), SAMPLES, "{}", r.display());
    }

    // A camera the samples do not have is an error naming the scene.
    let opts = OpenOptions {
        camera: "CAMERA_09".into(),
        ..keep_all()
    };
    let err = datasets::open(DatasetKind::Ddad, root, &opts)
        .expect_err("no such camera")
        .to_string();
    assert!(
        err.contains("scene_000000abc.json") && err.contains("no CAMERA_09 image datum"),
        "{err}"
    );
    // Static frames are dropped from training as for every real dataset (these are not).
    let s = datasets::open(DatasetKind::Ddad, root, &OpenOptions::default()).expect("opens");
    assert_eq!(s.train[0].frames.len(), SAMPLES);
}

#[test]
fn intrinsics_follow_resizing_to_the_training_size() {
    let tmp = tiny(PLAIN);
    let splits = datasets::open(DatasetKind::Ddad, tmp.path(), &keep_all()).expect("opens");
    let ds = SnippetDataset::new(splits.train, 3, 32, 96).expect("snippets");
    let k = ds.intrinsics_at_training_size(0);
    // 48x64 -> 32x96: x scales by 1.5, y by 2/3.
    for (got, want, name) in [
        (k.fx, 96.0, "fx"),
        (k.cx, 48.0, "cx"),
        (k.fy, 40.0, "fy"),
        (k.cy, 16.0, "cy"),
    ] {
        assert!((got - want).abs() < 1e-9, "{name} = {got}, expected {want}");
    }
    let batch = ds.load(&[0]).expect("loads");
    assert_eq!(batch.frames[0].len(), 3 * 32 * 96);
    assert_eq!(batch.intrinsics[0], k);
}

#[test]
fn a_lidar_point_lands_at_the_hand_computed_pixel_through_the_extrinsics() {
    let tmp = tiny(PLAIN);
    let index = DatasetIndex::open(tmp.path()).expect("index");
    let gt = ddad::ground_truth_samples(&index, DdadSplit::Val, "CAMERA_01").expect("gt");
    assert_eq!(gt.len(), SAMPLES);
    let s = &gt[2];
    assert_eq!(s.sample.index, 2);
    assert_eq!((s.projection.height, s.projection.width), (H, W));
    // The composed transform: lidar -> vehicle -> camera.
    let x = s.projection.lidar_to_camera.apply(P_NEAR);
    for (got, want) in x.iter().zip([-1.8, -0.1, 8.5]) {
        assert!((got - want).abs() < 1e-12, "{x:?}");
    }
    let (row, col, depth) = single_hit(&s.depth_map().expect("depth"));
    // u = 64·(-1.8/8.5) + 32 = 18.447, v = 60·(-0.1/8.5) + 24 = 23.294; the nearer of the two
    // points on that pixel; the one behind the camera and the one outside are dropped.
    assert_eq!((row, col), (23, 18));
    assert!((depth as f64 - 8.5).abs() < tol::GEOMETRY_F32, "{depth}");
    let (r, c, z) = s.projection.project(P_FAR).expect("in view");
    assert_eq!((r, c), (23, 18));
    assert!((z - 17.0).abs() < 1e-9, "{z}");
    assert!(s.projection.project(P_BEHIND).is_none());
    assert!(s.projection.project(P_OUTSIDE).is_none());

    // The pixel is truncated as DGP's astype(int): u in (-1, 0) is column 0, u = W is out.
    let p = LidarProjection {
        intrinsics: cbwloss::geometry::Intrinsics::new(10.0, 10.0, 0.0, 0.0),
        lidar_to_camera: Se3::identity(),
        height: 4,
        width: 4,
    };
    assert_eq!(
        p.project([-0.05, 0.25, 1.0]).map(|h| (h.0, h.1)),
        Some((2, 0))
    );
    assert_eq!(p.project([0.4, 0.0, 1.0]), None);
    assert_eq!(p.project([f64::NAN, 0.0, 1.0]), None);
}

#[test]
fn with_ego_poses_the_projection_follows_the_vehicle_between_lidar_and_camera() {
    let tmp = tiny(Spec {
        style: Style::ProtoNames,
        poses: true,
    });
    let index = DatasetIndex::open(tmp.path()).expect("index");
    let gt = ddad::ground_truth_samples(&index, DdadSplit::Train, "CAMERA_01").expect("gt");
    // The vehicle moved 0.5 m forward between the scan and the exposure (DGP's and
    // PackNet-SfM's pose_WC⁻¹·pose_WS): P_NEAR is at camera (-1.8, -0.1, 8.0):
    // u = 64·(-0.225) + 32 = 17.6, v = 60·(-0.0125) + 24 = 23.25.
    let map = gt[0].depth_map().expect("depth");
    assert!((map[23 * W + 17] as f64 - 8.0).abs() < tol::GEOMETRY_F32);
    assert!(
        (map[23 * W + 18] as f64 - 16.5).abs() < tol::GEOMETRY_F32,
        "P_FAR now has its own pixel"
    );
    assert_eq!(map.iter().filter(|d| **d > 0.0).count(), 2);
    // The camera poses (camera -> world) ride along with the sequence.
    let splits = datasets::open(DatasetKind::Ddad, tmp.path(), &keep_all()).expect("opens");
    let poses = splits.train[0].poses.as_ref().expect("poses");
    assert_eq!(poses.len(), SAMPLES);
    assert!((poses[0].t[0] - 7.0).abs() < 1e-12 && (poses[0].t[2] - 1.4).abs() < 1e-12);
}

#[test]
fn the_camel_case_spelling_with_numbers_as_strings_reads_the_same() {
    let a = tiny(PLAIN);
    let b = tiny(Spec {
        style: Style::Camel,
        poses: false,
    });
    let open = |r: &Path| datasets::open(DatasetKind::Ddad, r, &keep_all()).expect("opens");
    let (sa, sb) = (open(a.path()), open(b.path()));
    assert_eq!(sa.train[0].intrinsics, sb.train[0].intrinsics);
    assert_eq!(sa.val[0].frames.len(), sb.val[0].frames.len());
    let gt = |r: &Path| {
        let index = DatasetIndex::open(r).expect("index");
        ddad::ground_truth_samples(&index, DdadSplit::Train, "CAMERA_01").expect("gt")[0]
            .depth_map()
            .expect("depth")
    };
    assert_eq!(gt(a.path()), gt(b.path()));
    let calib = Calibration::read(&calib_file(b.path(), "000000")).expect("calibration");
    assert!(calib.sensor("lidar").expect("lidar").intrinsics.is_none());
}

#[test]
fn data_check_is_clean_on_the_tiny_dataset_and_counts_it() {
    let tmp = tiny(PLAIN);
    for decode in [true, false] {
        let opts = CheckOptions {
            decode,
            ..CheckOptions::default()
        };
        let report = check(DatasetKind::Ddad, tmp.path(), &opts, &|_| {});
        assert!(report.is_ok(), "{:#?}", report.problems);
        assert_eq!(
            (report.sequences, report.frames, report.snippets),
            (2, 10, 6)
        );
    }
    assert_eq!(
        cbwloss::data::check::count_frames(DatasetKind::Ddad, tmp.path(), "CAMERA_01"),
        10
    );
}

/// One way to break the tiny dataset, the file the error must name, and what it must say.
struct Damage {
    what: &'static str,
    apply: fn(&Path),
    names: fn(&Path) -> PathBuf,
    /// What `cbw data check` says of it.
    says: &'static str,
    /// What the readers say of it (the same, but for a missing file: the system's words).
    reader_says: &'static str,
    /// Whether opening for training finds it (point clouds are read for ground truth only).
    training_sees_it: bool,
}

fn edit_json(path: &Path, f: impl FnOnce(&mut Value)) {
    let mut v: Value =
        serde_json::from_str(&std::fs::read_to_string(path).expect("read")).expect("json");
    f(&mut v);
    std::fs::write(path, serde_json::to_string(&v).expect("json")).expect("write");
}

fn cloud_of(root: &Path, scene: &str, sample: usize) -> PathBuf {
    root.join(scene).join(format!(
        "point_cloud/LIDAR/{}.npz",
        1_000_000 + 100_000 * sample
    ))
}

fn image_of(root: &Path, scene: &str, sample: usize) -> PathBuf {
    root.join(scene).join(format!(
        "rgb/CAMERA_01/{}.png",
        1_000_000 + 100_000 * sample
    ))
}

fn damages() -> Vec<Damage> {
    vec![
        Damage {
            what: "index is not JSON",
            apply: |r| std::fs::write(r.join("ddad.json"), "{\"scene_splits\": [").expect("w"),
            names: |r| r.join("ddad.json"),
            says: "not a DGP dataset index",
            reader_says: "not a DGP dataset index",
            training_sees_it: true,
        },
        Damage {
            what: "index lists a scene not on disk",
            apply: |r| {
                edit_json(&r.join("ddad.json"), |v| {
                    v["scene_splits"]["1"]["filenames"][0] = json!("000009/scene_gone.json")
                })
            },
            names: |r| r.join("ddad.json"),
            says: "000009/scene_gone.json, which is not on disk",
            reader_says: "000009/scene_gone.json, which is not on disk",
            training_sees_it: true,
        },
        Damage {
            what: "index with a split key that is not a number",
            apply: |r| {
                edit_json(&r.join("ddad.json"), |v| {
                    let splits = v["scene_splits"].as_object_mut().expect("splits");
                    let train = splits.remove("0").expect("train");
                    splits.insert("train".into(), train);
                })
            },
            names: |r| r.join("ddad.json"),
            says: "scene_splits key `train`",
            reader_says: "scene_splits key `train`",
            training_sees_it: true,
        },
        Damage {
            what: "index names a scene by an absolute path",
            apply: |r| {
                edit_json(&r.join("ddad.json"), |v| {
                    v["scene_splits"]["1"]["filenames"][0] = json!("/tmp/elsewhere/scene.json")
                })
            },
            names: |r| r.join("ddad.json"),
            says: "is an absolute path",
            reader_says: "is an absolute path",
            training_sees_it: true,
        },
        Damage {
            what: "an image named by a path out of its scene's folder",
            apply: |r| {
                edit_json(&scene_file(r, "000000"), |v| {
                    v["data"][1]["datum"]["image"]["filename"] = json!("../../outside/x.png")
                })
            },
            names: |r| scene_file(r, "000000"),
            says: "leads out of",
            reader_says: "leads out of",
            training_sees_it: true,
        },
        Damage {
            what: "a point cloud named by an absolute path",
            apply: |r| {
                edit_json(&scene_file(r, "000001"), |v| {
                    v["data"][0]["datum"]["point_cloud"]["filename"] = json!("/etc/hostname")
                })
            },
            names: |r| scene_file(r, "000001"),
            says: "is an absolute path",
            reader_says: "is an absolute path",
            training_sees_it: true,
        },
        Damage {
            what: "a datum pose with a translation and a zero rotation",
            apply: |r| {
                edit_json(&scene_file(r, "000000"), |v| {
                    v["data"][1]["datum"]["image"]["pose"] =
                        json!({"translation": {"x": 1.5, "y": 0.0, "z": 0.2}, "rotation": {}})
                })
            },
            names: |r| scene_file(r, "000000"),
            says: "is not a rotation (a zero or non-finite quaternion)",
            reader_says: "is not a rotation (a zero or non-finite quaternion)",
            training_sees_it: true,
        },
        Damage {
            what: "a calibration key that is a path",
            apply: |r| {
                edit_json(&scene_file(r, "000000"), |v| {
                    v["samples"][0]["calibration_key"] = json!("../../../x/calib")
                })
            },
            names: |r| scene_file(r, "000000"),
            says: "is not a plain name",
            reader_says: "is not a plain name",
            training_sees_it: true,
        },
        Damage {
            what: "index lists a scene twice",
            apply: |r| {
                edit_json(&r.join("ddad.json"), |v| {
                    let files = v["scene_splits"]["1"]["filenames"]
                        .as_array_mut()
                        .expect("files");
                    files.push(files[0].clone());
                })
            },
            names: |r| r.join("ddad.json"),
            says: "twice",
            reader_says: "twice",
            training_sees_it: true,
        },
        Damage {
            what: "a sample listed twice",
            apply: |r| {
                edit_json(&scene_file(r, "000000"), |v| {
                    let samples = v["samples"].as_array_mut().expect("samples");
                    samples.push(samples[0].clone());
                })
            },
            names: |r| scene_file(r, "000000"),
            says: "a sample listed twice",
            reader_says: "a sample listed twice",
            training_sees_it: true,
        },
        Damage {
            what: "scene is not JSON",
            apply: |r| std::fs::write(scene_file(r, "000000"), "{\"samples\": 3}").expect("w"),
            names: |r| scene_file(r, "000000"),
            says: "not a DGP scene",
            reader_says: "not a DGP scene",
            training_sees_it: true,
        },
        Damage {
            what: "a sample lists a datum the scene does not hold",
            apply: |r| {
                edit_json(&scene_file(r, "000000"), |v| {
                    v["samples"][3]["datum_keys"][0] = json!("deadbeef")
                })
            },
            names: |r| scene_file(r, "000000"),
            says: "sample 3 (2020-01-01T00:00:03.000000Z): missing datum deadbeef",
            reader_says: "sample 3 (2020-01-01T00:00:03.000000Z): missing datum deadbeef",
            training_sees_it: true,
        },
        Damage {
            what: "a sample without the camera",
            apply: |r| {
                edit_json(&scene_file(r, "000000"), |v| {
                    let keys = v["samples"][1]["datum_keys"].as_array_mut().expect("keys");
                    keys.retain(|k| !k.as_str().unwrap_or("").contains("CAMERA_01"));
                })
            },
            names: |r| scene_file(r, "000000"),
            says: "no CAMERA_01 image datum (the sample has: CAMERA_05, LIDAR)",
            reader_says: "no CAMERA_01 image datum (the sample has: CAMERA_05, LIDAR)",
            training_sees_it: true,
        },
        Damage {
            what: "a point format that is not x y z",
            apply: |r| {
                edit_json(&scene_file(r, "000000"), |v| {
                    v["data"][0]["datum"]["point_cloud"]["point_format"] =
                        json!(["INTENSITY", "X", "Y", "Z"])
                })
            },
            names: |r| scene_file(r, "000000"),
            says: "does not start with X, Y, Z",
            reader_says: "does not start with X, Y, Z",
            training_sees_it: true,
        },
        Damage {
            what: "calibration missing",
            apply: |r| std::fs::remove_file(calib_file(r, "000000")).expect("rm"),
            names: |r| calib_file(r, "000000"),
            says: "No such file",
            reader_says: "No such file",
            training_sees_it: true,
        },
        Damage {
            what: "calibration without the camera",
            apply: |r| {
                edit_json(&calib_file(r, "000001"), |v| {
                    v["names"][1] = json!("CAMERA_02")
                })
            },
            names: |r| calib_file(r, "000001"),
            says: "no calibration for CAMERA_01 (it has: LIDAR, CAMERA_02, CAMERA_05)",
            reader_says: "no calibration for CAMERA_01 (it has: LIDAR, CAMERA_02, CAMERA_05)",
            training_sees_it: true,
        },
        Damage {
            what: "calibration lists of different lengths",
            apply: |r| {
                edit_json(&calib_file(r, "000000"), |v| {
                    v["extrinsics"].as_array_mut().expect("list").pop();
                })
            },
            names: |r| calib_file(r, "000000"),
            says: "3 names, 3 intrinsics and 2 extrinsics",
            reader_says: "3 names, 3 intrinsics and 2 extrinsics",
            training_sees_it: true,
        },
        Damage {
            what: "calibration with a zero quaternion",
            apply: |r| {
                edit_json(&calib_file(r, "000000"), |v| {
                    v["extrinsics"][1]["rotation"] = json!({"qw": 0, "qx": 0, "qy": 0, "qz": 0})
                })
            },
            names: |r| calib_file(r, "000000"),
            says: "CAMERA_01: extrinsics rotation",
            reader_says: "CAMERA_01: extrinsics rotation",
            training_sees_it: true,
        },
        Damage {
            what: "an implausible focal length (export-gt used to accept it)",
            apply: |r| {
                edit_json(&calib_file(r, "000001"), |v| {
                    v["intrinsics"][1]["fy"] = json!(1e29)
                })
            },
            names: |r| calib_file(r, "000001"),
            says: "implausible focal lengths",
            reader_says: "implausible focal lengths",
            training_sees_it: true,
        },
        Damage {
            what: "an image of another size than the scene declares (export-gt used to accept it)",
            apply: |r| {
                edit_json(&scene_file(r, "000001"), |v| {
                    v["data"][1]["datum"]["image"]["height"] = json!(99)
                })
            },
            names: |r| image_of(r, "000001", 0),
            says: "the scene declares",
            reader_says: "the scene declares",
            training_sees_it: false,
        },
        Damage {
            what: "a val scene with an empty samples list (export-gt used to accept it)",
            apply: |r| edit_json(&scene_file(r, "000001"), |v| v["samples"] = json!([])),
            names: |r| scene_file(r, "000001"),
            says: "no samples",
            reader_says: "no samples",
            training_sees_it: true,
        },
        Damage {
            what: "a distorted camera",
            apply: |r| {
                edit_json(&calib_file(r, "000000"), |v| {
                    v["intrinsics"][1]["k1"] = json!(0.1)
                })
            },
            names: |r| calib_file(r, "000000"),
            says: "not a pinhole camera (k1 = 0.1)",
            reader_says: "not a pinhole camera (k1 = 0.1)",
            training_sees_it: true,
        },
        Damage {
            what: "first image missing",
            apply: |r| std::fs::remove_file(image_of(r, "000000", 0)).expect("rm"),
            names: |r| image_of(r, "000000", 0),
            says: "missing image",
            reader_says: "No such file",
            training_sees_it: true,
        },
        Damage {
            what: "an image that is not a PNG",
            apply: |r| std::fs::write(image_of(r, "000001", 3), b"not a png").expect("w"),
            names: |r| image_of(r, "000001", 3),
            says: "cannot read image",
            reader_says: "cannot read image",
            // Training reads the first frame's header when opening, this one when loading.
            training_sees_it: false,
        },
        Damage {
            what: "point cloud is not a zip archive",
            apply: |r| std::fs::write(cloud_of(r, "000001", 2), b"PK nonsense").expect("w"),
            names: |r| cloud_of(r, "000001", 2),
            says: "not a .npz (zip) archive",
            reader_says: "not a .npz (zip) archive",
            training_sees_it: false,
        },
        Damage {
            what: "point cloud archive with two `data` arrays",
            apply: |r| {
                // The zip writer refuses a name twice: write two names of one length, then
                // rename the second (in its local header and the central directory).
                let path = cloud_of(r, "000001", 2);
                let a = npy_f64(&[4, 4], &[1.0; 16]);
                let b = npy_f64(&[4, 4], &[2.0; 16]);
                write_npz(&path, &[("data.npy", a), ("data.npx", b)], false);
                let mut bytes = std::fs::read(&path).expect("read");
                let mut renamed = 0;
                for i in 0..bytes.len() - 8 {
                    if &bytes[i..i + 8] == b"data.npx" {
                        bytes[i + 7] = b'y';
                        renamed += 1;
                    }
                }
                assert_eq!(renamed, 2, "local header and central directory");
                std::fs::write(&path, bytes).expect("write");
            },
            names: |r| cloud_of(r, "000001", 2),
            says: "a name appears twice",
            reader_says: "a name appears twice",
            training_sees_it: false,
        },
        Damage {
            what: "point cloud of the wrong shape",
            apply: |r| {
                write_npz(
                    &cloud_of(r, "000001", 1),
                    &[("data.npy", npy_f64(&[3, 2], &[0.0; 6]))],
                    true,
                )
            },
            names: |r| cloud_of(r, "000001", 1),
            says: "has shape [3, 2]; expected N x C with C >= 3",
            reader_says: "has shape [3, 2]; expected N x C with C >= 3",
            training_sees_it: false,
        },
        Damage {
            what: "point cloud without a data array",
            apply: |r| {
                write_npz(
                    &cloud_of(r, "000001", 0),
                    &[("points.npy", npy_f64(&[3, 3], &[0.0; 9]))],
                    false,
                )
            },
            names: |r| cloud_of(r, "000001", 0),
            says: "no `data` array in the archive (it holds: points.npy)",
            reader_says: "no `data` array in the archive (it holds: points.npy)",
            training_sees_it: false,
        },
        Damage {
            what: "point cloud of integers",
            apply: |r| {
                let mut bytes = npy_f64(&[2, 3], &[0.0; 6]);
                let at = bytes.windows(3).position(|w| w == b"<f8").expect("descr");
                bytes[at..at + 3].copy_from_slice(b"<i8");
                write_npz(&cloud_of(r, "000001", 4), &[("data.npy", bytes)], true)
            },
            names: |r| cloud_of(r, "000001", 4),
            says: "expected little-endian float32",
            reader_says: "expected little-endian float32",
            training_sees_it: false,
        },
        Damage {
            what: "point cloud missing",
            apply: |r| std::fs::remove_file(cloud_of(r, "000001", 3)).expect("rm"),
            names: |r| cloud_of(r, "000001", 3),
            says: "missing point cloud",
            reader_says: "missing point cloud",
            training_sees_it: false,
        },
    ]
}

#[test]
fn every_malformed_file_gives_an_error_naming_it() {
    for d in damages() {
        let tmp = tiny(PLAIN);
        let root = tmp.path();
        (d.apply)(root);
        let file = (d.names)(root);
        let name = file.display().to_string();
        // cbw data check (full decode and headers only) lists it with its file.
        for decode in [true, false] {
            let opts = CheckOptions {
                decode,
                ..CheckOptions::default()
            };
            let report = check(DatasetKind::Ddad, root, &opts, &|_| {});
            let lines: Vec<String> = report.problems.iter().map(|p| p.to_string()).collect();
            assert!(
                lines
                    .iter()
                    .any(|l| l.starts_with(&name) && l.contains(d.says)),
                "{} (decode {decode}): no problem naming {name} with `{}`: {lines:#?}",
                d.what,
                d.says
            );
        }
        // The readers stop at it with an error naming the file: opening for training, or
        // the ground truth (the point cloud read for the val split).
        let err = match datasets::open(DatasetKind::Ddad, root, &keep_all()) {
            Err(e) => {
                assert!(d.training_sees_it, "{}: training stops: {e}", d.what);
                e.to_string()
            }
            Ok(_) => {
                assert!(!d.training_sees_it, "{}: training opens it", d.what);
                let index = DatasetIndex::open(root).expect("index");
                let gt = ddad::ground_truth_samples(&index, DdadSplit::Val, "CAMERA_01");
                match gt {
                    Err(e) => e.to_string(),
                    Ok(gt) => gt
                        .iter()
                        .find_map(|s| s.depth_map().err())
                        .map(|e| e.to_string())
                        .unwrap_or_else(|| {
                            // An unreadable later frame: the loader names it.
                            let s = datasets::open(DatasetKind::Ddad, root, &keep_all())
                                .expect("opens");
                            let ds = SnippetDataset::new(s.val, 3, 32, 32).expect("snippets");
                            (0..ds.len())
                                .find_map(|i| ds.load(&[i]).err())
                                .map(|e| e.to_string())
                                .unwrap_or_default()
                        }),
                }
            }
        };
        assert!(
            err.contains(&name) && err.contains(d.reader_says),
            "{}: `{err}` should name {name} and say `{}`",
            d.what,
            d.reader_says
        );
    }
}

#[test]
fn npz_arrays_read_stored_and_deflated_in_f4_and_f8() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let f4 = NpyArray {
        shape: vec![2, 3],
        data: vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.5],
    };
    let f8 = npy_f64(&[2, 3], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.5]);
    for (i, (bytes, deflate)) in [
        (f4.to_npy_bytes(), false),
        (f4.to_npy_bytes(), true),
        (f8.clone(), false),
        (f8, true),
    ]
    .into_iter()
    .enumerate()
    {
        let p = tmp.path().join(format!("{i}.npz"));
        write_npz(
            &p,
            &[
                (
                    "other.npy",
                    NpyArray {
                        shape: vec![1],
                        data: vec![9.0],
                    }
                    .to_npy_bytes(),
                ),
                ("data.npy", bytes),
            ],
            deflate,
        );
        assert_eq!(NpyArray::read_npz(&p, "data").expect("reads"), f4, "{i}");
        assert_eq!(NpyArray::npz_shape(&p, "data").expect("shape"), vec![2, 3]);
        assert_eq!(ddad::point_cloud_shape(&p).expect("cloud"), (2, 3));
        assert_eq!(
            ddad::read_point_cloud(&p).expect("cloud"),
            vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.5]]
        );
    }
    // A member whose header promises more values than it holds: both readers say so.
    let p = tmp.path().join("short.npz");
    let mut bytes = f4.to_npy_bytes();
    bytes.truncate(bytes.len() - 4);
    write_npz(&p, &[("data.npy", bytes)], true);
    let err = NpyArray::read_npz(&p, "data")
        .expect_err("short")
        .to_string();
    assert!(
        err.contains("short.npz") && err.contains("needs 24 bytes"),
        "{err}"
    );
    let err = NpyArray::npz_shape(&p, "data")
        .expect_err("short")
        .to_string();
    assert!(
        err.contains("short.npz") && err.contains("the member has"),
        "{err}"
    );
}

#[test]
fn quaternions_give_the_rotation_dgp_means() {
    // DDAD's front-camera rotation: camera z (forward) = vehicle x, camera x = vehicle -y,
    // camera y = vehicle -z; a non-unit quaternion is normalised first.
    let (q, t) = EXT01;
    let r = Se3::from_quaternion(q.map(|v| 3.0 * v), t).expect("rotation");
    let want = [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]];
    for (got, want) in r.r.iter().flatten().zip(want.iter().flatten()) {
        assert!((got - want).abs() < 1e-12, "{:?}", r.r);
    }
    assert!(Se3::from_quaternion([0.0; 4], t).is_none());
    assert!(Se3::from_quaternion([f64::NAN, 0.0, 0.0, 1.0], t).is_none());
}

/// The calibration of DGP's test scene, recorded with DDAD's rig (provenance in
/// `tests/fixtures/ddad/PROVENANCE.md`; expected values from `make_expected.py` there).
#[test]
fn real_calibration_round_trip() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/ddad/c0e1a6f1c439b282be0066d8dfcad9dd54782030.json");
    let calib = Calibration::read(&path).expect("calibration");
    let names: Vec<&str> = calib.sensors.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["LIDAR", "CAMERA_01", "CAMERA_05", "CAMERA_06"]);
    assert!(calib
        .sensor(ddad::LIDAR)
        .expect("lidar")
        .intrinsics
        .is_none());
    let sample = |camera_pose, lidar_pose| CameraSample {
        index: 0,
        timestamp: String::new(),
        image: PathBuf::new(),
        declared_size: Some((1216, 1936)),
        camera_pose,
        point_cloud: None,
        lidar_pose,
        calibration: path.clone(),
    };
    let at = |camera: &str, pose: (Option<Se3>, Option<Se3>), point: [f64; 3]| {
        let (k, _) = calib.camera(camera).expect("camera");
        let p = LidarProjection {
            intrinsics: k,
            lidar_to_camera: ddad::lidar_to_camera(
                &sample(pose.0, pose.1),
                &calib,
                camera,
                ddad::LIDAR,
            )
            .expect("transform"),
            height: 1216,
            width: 1936,
        };
        p.project(point).expect("in view")
    };
    let close = |(row, col, z): (usize, usize, f64), want: (usize, usize, f64)| {
        assert_eq!((row, col), (want.0, want.1));
        assert!((z - want.2).abs() < 1e-9, "{z} vs {}", want.2);
    };
    // Lidar -> vehicle -> camera (u 921.515, v 681.610; u 352.034, v 679.081).
    close(
        at("CAMERA_01", (None, None), [20.0, 1.0, 0.5]),
        (681, 921, 18.370049456600157),
    );
    close(
        at("CAMERA_05", (None, None), [3.0, 12.0, 0.8]),
        (679, 352, 10.228684426095388),
    );
    // Through sample 0's ego-poses of the same scene (u 921.516, v 681.611).
    let pose = |q: [f64; 4], t: [f64; 3]| Se3::from_quaternion(q, t);
    let lidar = pose(
        [
            0.28545389542589,
            -0.004540543911506,
            -0.007592118056907001,
            0.9583516143830411,
        ],
        [400.8593689910042, -259.6111707515531, 12.499000373030404],
    );
    let camera = pose(
        [
            0.61311094238411,
            -0.6216371356613251,
            -0.348672631921702,
            0.34071929743477103,
        ],
        [399.3249350472359, -258.9284766421493, 13.842218114864506],
    );
    close(
        at("CAMERA_01", (camera, lidar), [20.0, 1.0, 0.5]),
        (681, 921, 18.370049514303286),
    );
    // The paper's 384x640 from 1216x1936.
    let (k, _) = calib.camera("CAMERA_01").expect("camera");
    let r = k.resized((1216, 1936), (384, 640));
    for (got, want) in [
        (r.fx, 716.5925966430389),
        (r.fy, 680.9150510343815),
        (r.cx, 314.5518459924053),
        (r.cy, 191.049249202786),
    ] {
        assert!((got - want).abs() < 1e-9, "{got} vs {want}");
    }
}

/// The `ddad` protocol resizes the predicted depth as PackNet-SfM does (bilinear, corners
/// aligned), not the disparity with half-pixel centres as monodepth2.
#[test]
fn the_ddad_protocol_resizes_depth_with_corners_aligned_as_packnet_sfm() {
    use cbwloss::eval::protocol::{
        resize_bilinear_align_corners, score_predictions, GroundTruthMap, PredictionMap, Protocol,
        ProtocolOptions,
    };
    // PyTorch: interpolate([[1, 3]], size=(1, 4), mode='bilinear', align_corners=True).
    let out = resize_bilinear_align_corners(&[1.0, 3.0], 1, 2, 1, 4);
    for (got, want) in out.iter().zip([1.0, 5.0 / 3.0, 7.0 / 3.0, 3.0]) {
        assert!((got - want).abs() < 1e-6, "{out:?}");
    }
    let out = resize_bilinear_align_corners(&[0.0, 1.0, 2.0, 3.0], 2, 2, 3, 3);
    assert_eq!(out, vec![0.0, 0.5, 1.0, 1.0, 1.5, 2.0, 2.0, 2.5, 3.0]);
    assert_eq!(
        resize_bilinear_align_corners(&[4.0, 6.0], 1, 2, 1, 1),
        vec![4.0]
    );
    // Depth 1 and 3 resized to three pixels is 1, 2, 3: exact against that ground truth;
    // through the disparity (monodepth2's resize) the middle would be 1.5.
    let pred = [PredictionMap {
        height: 1,
        width: 2,
        values: &[1.0, 3.0],
        disparity: false,
    }];
    let gt = [GroundTruthMap {
        height: 1,
        width: 3,
        values: &[1.0, 2.0, 3.0],
    }];
    let opts = |protocol| ProtocolOptions {
        protocol,
        cap: 200.0,
        median_scaling: false,
    };
    let ddad = score_predictions(&pred, &gt, &opts(Protocol::Ddad)).expect("scores");
    assert!(ddad.metrics.abs_rel < 1e-7, "{:?}", ddad.metrics);
    let synthetic = score_predictions(&pred, &gt, &opts(Protocol::Synthetic)).expect("scores");
    assert!(synthetic.metrics.abs_rel > 0.05, "{:?}", synthetic.metrics);
}

/// Everything a command reads of the dataset: training's open and every snippet of both
/// splits, and the val split's lidar ground truth with every map. The first error's text.
fn read_all(root: &Path) -> Result<(), String> {
    let sets = datasets::open(DatasetKind::Ddad, root, &keep_all()).map_err(|e| e.to_string())?;
    for split in [sets.train, sets.val] {
        let ds = SnippetDataset::new(split, 3, 32, 32).map_err(|e| e.to_string())?;
        for i in 0..ds.len() {
            ds.load(&[i]).map_err(|e| e.to_string())?;
        }
    }
    let index = DatasetIndex::open(root).map_err(|e| e.to_string())?;
    let gt = ddad::ground_truth_samples(&index, DdadSplit::Val, "CAMERA_01")
        .map_err(|e| e.to_string())?;
    for s in &gt {
        s.depth_map().map_err(|e| e.to_string())?;
    }
    Ok(())
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(48))]

    /// A scene file with bytes changed and cut, as a hostile user would: `cbw data check` and
    /// the readers agree (data check clean exactly when everything reads), no panic, and every
    /// refusal names a file of the dataset.
    #[test]
    fn a_mutated_scene_is_refused_alike_by_data_check_and_the_readers(
        val in proptest::bool::ANY,
        flips in proptest::collection::vec((0.0f64..1.0, proptest::num::u8::ANY), 0..4),
        cut in 0.0f64..1.5,
    ) {
        let tmp = tiny(PLAIN);
        let root = tmp.path();
        let file = scene_file(root, if val { "000001" } else { "000000" });
        let mut bytes = std::fs::read(&file).expect("scene");
        for (at, v) in flips {
            let i = ((bytes.len() as f64 * at) as usize).min(bytes.len() - 1);
            bytes[i] = v;
        }
        if cut < 1.0 {
            bytes.truncate((bytes.len() as f64 * cut) as usize);
        }
        std::fs::write(&file, &bytes).expect("writes");
        let report = check(DatasetKind::Ddad, root, &CheckOptions::default(), &|_| {});
        let problems: Vec<String> = report.problems.iter().map(|p| p.to_string()).collect();
        let root_name = root.display().to_string();
        for p in &problems {
            proptest::prop_assert!(p.starts_with(&root_name), "a problem names its file: {p}");
        }
        match read_all(root) {
            Ok(()) => proptest::prop_assert!(
                problems.is_empty(),
                "the readers accept what data check refuses: {problems:#?}"
            ),
            Err(e) => {
                proptest::prop_assert!(
                    !problems.is_empty(),
                    "data check is clean where a reader refuses: {e}"
                );
                proptest::prop_assert!(e.contains(&root_name), "the refusal names its file: {e}");
            }
        }
    }
}
