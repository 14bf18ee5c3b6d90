//! Every reader of user files, fed arbitrary bytes and damaged valid files: an error or a
//! value, never a panic (a panic in the binary is exit 101 with a backtrace, not a message).

use std::path::Path;

use cbwloss::{
    config::Config,
    data::{datasets, ddad, image_io, kitti, sequence},
    eval::trajectory::Trajectory,
    io::NpyArray,
    train::{checkpoint, checkpoint::TrainState, metrics_log::MetricsLog},
};
use proptest::prelude::*;

/// Runs every path-based reader on `bytes` written to a file; any outcome but a panic passes.
fn read_everything(dir: &Path, bytes: &[u8]) {
    let path = dir.join("input");
    std::fs::write(&path, bytes).expect("writes the input");
    let _ = NpyArray::from_npy_bytes(bytes);
    let _ = Trajectory::read(&path, None);
    let _ = sequence::read_cam_txt(&path);
    let _ = sequence::read_kitti_poses(&path);
    let _ = kitti::CalibFile::read(&path);
    let _ = kitti::read_split(&path);
    let _ = kitti::read_velodyne(&path);
    let _ = ddad::DatasetIndex::read(&path);
    if let Ok(scene) = ddad::Scene::read(&path) {
        let _ = scene.camera_samples("CAMERA_01", ddad::LIDAR);
    }
    if let Ok(c) = ddad::Calibration::read(&path) {
        let _ = c.camera("CAMERA_01");
    }
    let _ = ddad::read_point_cloud(&path);
    let _ = ddad::point_cloud_shape(&path);
    let _ = NpyArray::read_npz(&path, "data");
    let _ = datasets::read_intrinsics_json(&path, (64, 128));
    let _ = MetricsLog::read(&path);
    let _ = image_io::read_rgb(&path);
    let _ = image_io::read_depth16(&path);
    let _ = image_io::read_mask(&path);
    let text = String::from_utf8_lossy(bytes);
    let _ = Config::from_toml_str(&text).map(|c| c.resolve());
    if let Ok(s) = serde_json::from_slice::<TrainState>(bytes) {
        let _ = s.validate(3);
    }
    let ckpt = dir.join("ckpt");
    std::fs::create_dir_all(&ckpt).expect("dir");
    std::fs::write(ckpt.join(checkpoint::MANIFEST_FILE), bytes).expect("writes");
    let _ = checkpoint::read_manifest(&ckpt);
}

/// Valid files of each format, to damage.
fn valid_inputs() -> Vec<Vec<u8>> {
    let npy = NpyArray {
        shape: vec![2, 3],
        data: vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
    }
    .to_npy_bytes();
    let mut png = std::io::Cursor::new(Vec::new());
    image::RgbImage::from_pixel(5, 4, image::Rgb([10, 200, 30]))
        .write_to(&mut png, image::ImageFormat::Png)
        .expect("png");
    let mut jpeg = std::io::Cursor::new(Vec::new());
    image::RgbImage::from_pixel(8, 8, image::Rgb([10, 200, 30]))
        .write_to(&mut jpeg, image::ImageFormat::Jpeg)
        .expect("jpeg");
    let npz = {
        use std::io::Write;
        let mut z = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
        let opts = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Deflated);
        z.start_file("data.npy", opts).expect("member");
        z.write_all(&npy).expect("write");
        z.finish().expect("zip").into_inner()
    };
    let calibration = std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/ddad/c0e1a6f1c439b282be0066d8dfcad9dd54782030.json"),
    )
    .expect("calibration fixture");
    let scene = br#"{"samples": [{"datum_keys": ["a", "b"], "calibration_key": "c"}],
        "data": [{"key": "a", "id": {"name": "CAMERA_01"}, "datum": {"image":
        {"filename": "rgb/CAMERA_01/1.png", "height": 4, "width": "6", "pose": {"rotation":
        {"qw": 1}}}}}, {"key": "b", "id": {"name": "LIDAR"}, "datum": {"point_cloud":
        {"filename": "point_cloud/LIDAR/1.npz", "point_format": ["X", "Y", "Z"]}}}]}"#
        .to_vec();
    vec![
        npz,
        calibration,
        scene,
        npy,
        png.into_inner(),
        jpeg.into_inner(),
        b"1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0.5 0 1 0 0 0 0 1 1\n".to_vec(),
        b"0.0 0 0 0 0 0 0 1\n0.1 1 0 0 0 0 0 1\n".to_vec(),
        b"92.8 0 79.5\n0 122.88 31.5\n0 0 1\n".to_vec(),
        b"calib_time: 09-Jan-2012\nP_rect_02: 1 0 2 0 0 1 2 0 0 0 1 0\nS_rect_02: 1242 375\n"
            .to_vec(),
        b"2011_09_26/2011_09_26_drive_0002_sync 69 l\n".to_vec(),
        br#"{"K": [[0.58, 0, 0.5, 0], [0, 1.92, 0.5, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}"#.to_vec(),
        b"[train]\nbatch_size = 2\nlearning_rate = 1e-4\n".to_vec(),
        br#"{"step": 3, "epoch": 1, "batch_in_epoch": 0}"#.to_vec(),
        br#"{"kind":"train","step":0,"epoch":0,"total":0.5,"terms":{},"data_ms":1.0,"step_ms":2.0}"#
            .to_vec(),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(96))]

    #[test]
    fn arbitrary_bytes_never_panic_a_reader(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        let tmp = tempfile::tempdir().expect("tempdir");
        read_everything(tmp.path(), &bytes);
    }

    #[test]
    fn damaged_valid_files_never_panic_a_reader(
        which in 0usize..15,
        cut in 0.0f64..1.0,
        flips in proptest::collection::vec((0.0f64..1.0, any::<u8>()), 0..6),
    ) {
        let mut bytes = valid_inputs()[which].clone();
        for (at, v) in flips {
            let i = ((bytes.len() as f64 * at) as usize).min(bytes.len().saturating_sub(1));
            if let Some(b) = bytes.get_mut(i) {
                *b = v;
            }
        }
        let keep = ((bytes.len() as f64) * (0.5 + cut / 2.0)).ceil() as usize;
        bytes.truncate(keep);
        let tmp = tempfile::tempdir().expect("tempdir");
        read_everything(tmp.path(), &bytes);
    }

    #[test]
    fn npy_headers_with_arbitrary_shapes_never_panic(shape in "[ -~é(),0-9]{0,30}") {
        let header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape}, }}");
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
        bytes.extend_from_slice(header.as_bytes());
        bytes.extend_from_slice(&[0u8; 24]);
        let _ = NpyArray::from_npy_bytes(&bytes);
    }
}

/// The three inputs the fuzzing found (issue 16): each is an error, not a panic.
#[test]
fn npy_shapes_that_used_to_panic_are_errors() {
    let with_shape = |shape: &str| {
        let header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape}, }}");
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
        bytes.extend_from_slice(header.as_bytes());
        NpyArray::from_npy_bytes(&bytes)
    };
    for shape in ["), ", "(é, 2)", "(4611686018427387904, 1, 1)"] {
        let r = with_shape(shape);
        assert!(r.is_err(), "{shape}: {r:?}");
    }
    // A zero dimension parses (NumPy allows it) but cannot be scored.
    let empty = with_shape("(12, 32, 0)").expect("an empty array is valid .npy");
    assert_eq!(empty.shape, vec![12, 32, 0]);
    let pred = cbwloss::eval::protocol::PredictionMap {
        height: 32,
        width: 0,
        values: &[],
        disparity: false,
    };
    assert!(cbwloss::eval::protocol::prediction_at_gt_size(&pred, 4, 4, 0).is_err());
}

/// The headers that panic the `npyz` crate (an element count overflowing u64; see `NpyArray`'s
/// comment for why we keep our reader) and deeply nested shapes: errors here.
#[test]
fn npy_shapes_that_overflow_or_nest_are_errors() {
    let with_shape = |shape: &str| {
        let header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape}, }}");
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
        bytes.extend_from_slice(header.as_bytes());
        bytes.extend_from_slice(&[0u8; 4]);
        NpyArray::from_npy_bytes(&bytes)
    };
    let deep = format!("{}1{}", "(".repeat(5000), ")".repeat(5000));
    for shape in [
        "(4611686018427387904, 4, 4)",
        "(18446744073709551615, 18446744073709551615)",
        "(18446744073709551616,)",
        deep.as_str(),
    ] {
        let r = with_shape(shape);
        assert!(r.is_err(), "{}: {r:?}", &shape[..shape.len().min(40)]);
    }
}

#[test]
fn an_impossible_training_position_is_refused() {
    let state = |step, epoch, batch_in_epoch| TrainState {
        step,
        epoch,
        batch_in_epoch,
        ..Default::default()
    };
    assert!(state(7, 2, 1).validate(3).is_ok());
    assert!(state(5, 0, 99999).validate(3).is_err());
    assert!(state(8, 2, 1).validate(3).is_err(), "2 x 3 + 1 != 8");
    assert!(state(usize::MAX, usize::MAX, 1).validate(3).is_err());
}

/// The one rule for paths read from data files: relative to the folder of the file that
/// names them, never out of it, never absolute.
#[test]
fn paths_named_by_data_files_stay_in_their_folder() {
    use cbwloss::io::path_within;
    let dir = std::path::Path::new("data/scene");
    for ok in [
        "rgb/CAMERA_01/1.png",
        "./a.png",
        "a/../b.png",
        "a/./b/../../c.png",
    ] {
        assert_eq!(path_within(dir, ok), Ok(dir.join(ok)), "{ok}");
    }
    for (bad, says) in [
        ("/etc/passwd", "absolute"),
        ("../x.png", "leads out of"),
        ("a/../../x.png", "leads out of"),
        ("rgb/../..", "leads out of"),
        ("", "names no file"),
        (".", "names no file"),
        ("a/..", "names no file"),
    ] {
        let e = path_within(dir, bad).expect_err(bad);
        assert!(e.contains(says), "{bad}: {e}");
    }
}
