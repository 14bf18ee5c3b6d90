//! The real `cbw` binary on a tiny DDAD dataset in its released DGP layout: `data check`,
//! `train`, `eval depth --checkpoint`, `eval export-gt` and `eval depth --pred` on the export,
//! and a broken file named by each.

use std::{
    io::Write,
    path::{Path, PathBuf},
    process::Output,
};

mod kit;
use kit::{cbw, text};

use serde_json::json;

const H: usize = 48;
const W: usize = 64;

/// A `.npy` of little-endian float64 values.
fn npy_f64(shape: &[usize], data: &[f64]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let mut header = format!(
        "{{'descr': '<f8', 'fortran_order': False, 'shape': ({}), }}",
        dims.join(", ")
    );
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

/// One scene of five samples: CAMERA_01 (DDAD's front-camera rotation, 1.5 m ahead, 0.2 m
/// left, 1.4 m up; fx 64, fy 60, cx 32, cy 24) and LIDAR (in the vehicle frame). Every scan
/// holds the vehicle-frame points (10, 2, 1.5): camera (-1.8, -0.1, 8.5), pixel (23, 18); and
/// (30, 0, -1): camera (0.2, 2.4, 28.5), u = 32.45, v = 29.05, pixel (29, 32).
fn write_scene(root: &Path, name: &str) -> String {
    let dir = root.join(name);
    std::fs::create_dir_all(dir.join("calibration")).unwrap();
    let calibration = json!({
        "names": ["LIDAR", "CAMERA_01"],
        "intrinsics": [
            {"fx": 0.0, "fy": 0.0, "cx": 0.0, "cy": 0.0, "skew": 0.0},
            {"fx": 64.0, "fy": 60.0, "cx": 32.0, "cy": 24.0, "skew": 0.0},
        ],
        "extrinsics": [
            {"rotation": {"qw": 1.0, "qx": 0.0, "qy": 0.0, "qz": 0.0},
             "translation": {"x": 0.0, "y": 0.0, "z": 0.0}},
            {"rotation": {"qw": 0.5, "qx": -0.5, "qy": 0.5, "qz": -0.5},
             "translation": {"x": 1.5, "y": 0.2, "z": 1.4}},
        ],
    });
    std::fs::write(dir.join("calibration/calib.json"), calibration.to_string()).unwrap();
    let (mut data, mut samples) = (Vec::new(), Vec::new());
    for i in 0..5usize {
        let ts = 1000 + i;
        let image = format!("rgb/CAMERA_01/{ts}.png");
        let cloud = format!("point_cloud/LIDAR/{ts}.npz");
        std::fs::create_dir_all(dir.join("rgb/CAMERA_01")).unwrap();
        let img = image::RgbImage::from_fn(W as u32, H as u32, |x, y| {
            let v = ((x as usize + 7 * i) / 8 + y as usize / 8) % 2;
            image::Rgb([(40 + 150 * v) as u8, (x * 3) as u8, y as u8])
        });
        img.save(dir.join(&image)).unwrap();
        std::fs::create_dir_all(dir.join("point_cloud/LIDAR")).unwrap();
        let mut z = zip::ZipWriter::new(std::fs::File::create(dir.join(&cloud)).unwrap());
        z.start_file(
            "data.npy",
            zip::write::SimpleFileOptions::default()
                .compression_method(zip::CompressionMethod::Deflated),
        )
        .unwrap();
        let points = [10.0, 2.0, 1.5, 0.3, 30.0, 0.0, -1.0, 0.7];
        z.write_all(&npy_f64(&[2, 4], &points)).unwrap();
        z.finish().unwrap();
        for (sensor, datum) in [
            ("LIDAR", json!({"point_cloud": {"filename": cloud}})),
            (
                "CAMERA_01",
                json!({"image": {"filename": image, "height": H, "width": W}}),
            ),
        ] {
            data.push(
                json!({"id": {"name": sensor}, "key": format!("{sensor}{i}"), "datum": datum}),
            );
        }
        samples.push(json!({
            "datum_keys": [format!("LIDAR{i}"), format!("CAMERA_01{i}")],
            "calibration_key": "calib",
        }));
    }
    let file = format!("{name}/scene_{name}.json");
    std::fs::write(
        root.join(&file),
        json!({"samples": samples, "data": data}).to_string(),
    )
    .unwrap();
    file
}

fn write_ddad(root: &Path) {
    let train = write_scene(root, "000000");
    let val = write_scene(root, "000001");
    std::fs::write(
        root.join("ddad.json"),
        json!({"scene_splits": {"0": {"filenames": [train]}, "1": {"filenames": [val]}}})
            .to_string(),
    )
    .unwrap();
}

/// The f32 values of a `.npy` written by cbw (`<f4`, version 1).
fn npy_values(path: &Path) -> Vec<f32> {
    let bytes = std::fs::read(path).unwrap();
    let start = 10 + u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    bytes[start..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

#[test]
fn ddad_checks_trains_evaluates_and_exports_ground_truth_in_place() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("ddad_train_val");
    write_ddad(&root);
    let data = root.to_str().unwrap();

    let out = cbw(&["data", "check", "--data", data, "--dataset", "ddad"]);
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        text(&out).contains("2 sequences, 10 frames, 6 snippets of 3 frames; no problems"),
        "{}",
        text(&out)
    );

    let run: PathBuf = tmp.path().join("run");
    let out = cbw(&[
        "train",
        "--data",
        data,
        "--dataset",
        "ddad",
        "--size",
        "64x64",
        "--batch-size",
        "1",
        "--max-steps",
        "2",
        "--run-dir",
        run.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out));
    let config = std::fs::read_to_string(run.join("config.toml")).unwrap();
    assert!(
        config.contains("dataset = \"ddad\"") && config.contains("camera = \"CAMERA_01\""),
        "{config}"
    );

    // Our model on the val split against the projected lidar, at the images' full size.
    let out = cbw(&[
        "eval",
        "depth",
        "--checkpoint",
        run.to_str().unwrap(),
        "--data",
        data,
        "--dataset",
        "ddad",
    ]);
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        text(&out).contains("Protocol `ddad`, cap 200 m, 5 images"),
        "{}",
        text(&out)
    );

    // The export: one map per val sample at 48x64, the points at (23, 18) and (29, 32);
    // files.txt names each map's image.
    let gt = tmp.path().join("gt");
    let out = cbw(&[
        "eval",
        "export-gt",
        "--dataset",
        "ddad",
        "--data",
        data,
        "--out",
        gt.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out));
    let map = npy_values(&gt.join("000004.npy"));
    assert_eq!(map.len(), H * W);
    assert!(
        (map[23 * W + 18] - 8.5).abs() < 1e-4,
        "{}",
        map[23 * W + 18]
    );
    assert!(
        (map[29 * W + 32] - 28.5).abs() < 1e-4,
        "{}",
        map[29 * W + 32]
    );
    assert_eq!(map.iter().filter(|d| **d > 0.0).count(), 2);
    let files = std::fs::read_to_string(gt.join("files.txt")).unwrap();
    assert_eq!(files.lines().count(), 5);
    assert!(
        files.starts_with("000000 000001/rgb/CAMERA_01/1000.png\n"),
        "{files}"
    );

    // Anyone's predictions scored against the export (5 maps of 10 m at 24x32).
    let pred = tmp.path().join("pred.npy");
    std::fs::write(&pred, npy_f64(&[5, 24, 32], &vec![10.0; 5 * 24 * 32])).unwrap();
    let out = cbw(&[
        "eval",
        "depth",
        "--pred",
        pred.to_str().unwrap(),
        "--gt",
        gt.to_str().unwrap(),
        "--protocol",
        "ddad",
        "--no-median-scaling",
    ]);
    assert!(out.status.success(), "{}", text(&out));
    // AbsRel per map: (1.5 / 8.5 + 18.5 / 28.5) / 2 = 0.4128.
    assert!(
        text(&out).contains("| all pixels | 0.4128 |"),
        "{}",
        text(&out)
    );

    // A calibration without the camera: check, train and export name the file and fail.
    let calib = root.join("000001/calibration/calib.json");
    let body = std::fs::read_to_string(&calib).unwrap();
    std::fs::write(&calib, body.replace("CAMERA_01", "CAMERA_02")).unwrap();
    let named = |o: &Output| {
        assert!(!o.status.success(), "{}", text(o));
        assert!(
            text(o).contains(calib.to_str().unwrap())
                && text(o).contains("no calibration for CAMERA_01"),
            "{}",
            text(o)
        );
    };
    named(&cbw(&[
        "data",
        "check",
        "--data",
        data,
        "--dataset",
        "ddad",
    ]));
    named(&cbw(&[
        "train",
        "--data",
        data,
        "--dataset",
        "ddad",
        "--size",
        "64x64",
        "--run-dir",
        tmp.path().join("run2").to_str().unwrap(),
    ]));
    let gt2 = tmp.path().join("gt2");
    named(&cbw(&[
        "eval",
        "export-gt",
        "--dataset",
        "ddad",
        "--data",
        data,
        "--out",
        gt2.to_str().unwrap(),
    ]));
    assert!(!gt2.exists(), "nothing written");
    // An unknown split name is refused with the choices.
    let out = cbw(&[
        "eval",
        "export-gt",
        "--dataset",
        "ddad",
        "--data",
        data,
        "--split",
        "dev",
        "--out",
        gt2.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(
        text(&out).contains("expected train, val or test"),
        "{}",
        text(&out)
    );
}
