//! Evaluation against independent references: golden values from the NumPy script
//! `tests/fixtures/eval/make_fixtures.py` (monodepth2's depth protocol, SfMLearner's snippet
//! ATE, the KITTI devkit's t_err/r_err, Umeyama's Sim(3) by SVD), hand-derived small cases
//! (crops, the half-pixel resize, the velodyne projection), properties of the metrics, and the
//! file formats' round trips and errors.

use std::path::Path;

use cbwloss::{
    data::kitti::{read_split, read_velodyne, VeloProjection},
    eval::{
        depth_metrics::{DepthEvalOptions, DepthMetricsAccumulator},
        pose::steps_of,
        protocol::{
            garg_crop, resize_bilinear_half_pixel, score_predictions, GroundTruthMap,
            PredictionMap, Protocol, ProtocolOptions,
        },
        split::{ate_scores, image_scaled, mean_step, own_mean_odometry_ate, window_ates},
        trajectory::{
            quaternion_to_rotation, rotation_to_quaternion, score_trajectory, umeyama_sim3,
            Trajectory, TrajectoryFormat,
        },
    },
    geometry::Se3,
    io::NpyArray,
};
use proptest::prelude::*;
use serde_json::Value;

use crate::common::tol;

fn golden() -> Value {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/eval/eval_golden.json");
    serde_json::from_str(&std::fs::read_to_string(path).expect("golden file")).expect("json")
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

fn poses(v: &Value) -> Vec<Se3> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|row| {
            let f = floats(row);
            Se3::from_row_major_3x4(&f.try_into().expect("12 numbers"))
        })
        .collect()
}

fn close(got: f64, want: f64, rel: f64, what: &str) {
    let err = (got - want).abs() / want.abs().max(1e-12);
    assert!(
        err < rel,
        "{what}: got {got}, want {want} (relative error {err:.2e})"
    );
}

fn eigen_golden(median_scaling: bool, key: &str) {
    let g = golden();
    let d = &g["depth"];
    let (h, w) = (
        d["height"].as_u64().unwrap() as usize,
        d["width"].as_u64().unwrap() as usize,
    );
    let gts: Vec<Vec<f32>> = d["gt"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| floats(v).iter().map(|x| *x as f32).collect())
        .collect();
    let preds: Vec<Vec<f32>> = d["pred"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| floats(v).iter().map(|x| *x as f32).collect())
        .collect();
    let pm: Vec<PredictionMap> = preds
        .iter()
        .map(|p| PredictionMap {
            height: h,
            width: w,
            values: p,
            disparity: false,
        })
        .collect();
    let gm: Vec<GroundTruthMap> = gts
        .iter()
        .map(|v| GroundTruthMap {
            height: h,
            width: w,
            values: v,
        })
        .collect();
    let opts = ProtocolOptions {
        protocol: Protocol::Eigen,
        cap: 80.0,
        median_scaling,
    };
    let got = score_predictions(&pm, &gm, &opts).expect("scores");
    let want = floats(&d[key]["metrics"]);
    for (name, (g, w)) in ["abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"]
        .iter()
        .zip(got.metrics.values().iter().zip(&want))
    {
        close(*g, *w, tol::EVAL_GOLDEN_REL, name);
    }
    if median_scaling {
        close(
            got.ratio_median.unwrap(),
            d[key]["ratio_median"].as_f64().unwrap(),
            tol::EVAL_GOLDEN_REL,
            "ratio median",
        );
        close(
            got.ratio_std.unwrap(),
            d[key]["ratio_std"].as_f64().unwrap(),
            tol::EVAL_GOLDEN_REL,
            "ratio std",
        );
    } else {
        assert!(got.ratio_median.is_none());
    }
}

#[test]
fn eigen_protocol_matches_numpy_golden_with_median_scaling() {
    eigen_golden(true, "eigen_median");
}

#[test]
fn eigen_protocol_matches_numpy_golden_without_median_scaling() {
    eigen_golden(false, "eigen_no_median");
}

#[test]
fn garg_crop_indices_match_numpy_for_every_kitti_size() {
    let g = golden();
    for (size, want) in g["depth"]["crops"].as_object().unwrap() {
        let (h, w) = size.split_once('x').unwrap();
        let (h, w): (usize, usize) = (h.parse().unwrap(), w.parse().unwrap());
        let (r0, r1, c0, c1) = garg_crop(h, w);
        let want: Vec<usize> = floats(want).iter().map(|v| *v as usize).collect();
        assert_eq!(vec![r0, r1, c0, c1], want, "{size}");
    }
    // The hand value.
    assert_eq!(garg_crop(375, 1242), (153, 371, 44, 1197));
}

#[test]
fn half_pixel_resize_matches_opencv_by_hand() {
    // 1x2 -> 1x4: source x = (x + 0.5) / 2 - 0.5 = -0.25, 0.25, 0.75, 1.25, clamped to [0, 1].
    let out = resize_bilinear_half_pixel(&[0.0, 1.0], 1, 2, 1, 4);
    assert_eq!(out, vec![0.0, 0.25, 0.75, 1.0]);
    // Same size is the identity; 4 -> 2 averages pairs.
    assert_eq!(
        resize_bilinear_half_pixel(&[1.0, 2.0], 1, 2, 1, 2),
        vec![1.0, 2.0]
    );
    assert_eq!(
        resize_bilinear_half_pixel(&[0.0, 1.0, 2.0, 3.0], 1, 4, 1, 2),
        vec![0.5, 2.5]
    );
}

#[test]
fn snippet_ate_from_trajectories_matches_sfmlearner_golden() {
    let g = golden();
    let t = &g["trajectory"];
    let (gt, pred) = (poses(&t["gt"]), poses(&t["pred"]));
    let s = ate_scores(&window_ates(&gt, &steps_of(&pred)));
    assert_eq!(s.snippets as u64, t["snippets"].as_u64().unwrap());
    close(
        s.mean,
        t["snippet_ate_mean"].as_f64().unwrap(),
        tol::EVAL_GOLDEN_REL,
        "ATE mean",
    );
    close(
        s.std,
        t["snippet_ate_std"].as_f64().unwrap(),
        tol::EVAL_GOLDEN_REL,
        "ATE std",
    );
}

#[test]
fn sim3_alignment_and_devkit_errors_match_numpy_golden() {
    let g = golden();
    let t = &g["trajectory"];
    let (gt, pred) = (poses(&t["gt"]), poses(&t["pred"]));
    let src: Vec<[f64; 3]> = pred.iter().map(|p| p.t).collect();
    let dst: Vec<[f64; 3]> = gt.iter().map(|p| p.t).collect();
    let sim = umeyama_sim3(&src, &dst).expect("alignment");
    close(
        sim.scale,
        t["sim3_scale"].as_f64().unwrap(),
        tol::EVAL_GOLDEN_REL,
        "scale",
    );
    let r = floats(&t["sim3_rotation"]);
    let tr = floats(&t["sim3_translation"]);
    for i in 0..3 {
        for j in 0..3 {
            assert!((sim.rt.r[i][j] - r[i * 3 + j]).abs() < 1e-9, "R[{i}][{j}]");
        }
        assert!((sim.rt.t[i] - tr[i]).abs() < 1e-9, "t[{i}]");
    }
    let scores = score_trajectory(&gt, &pred).expect("scores");
    close(
        scores.ate.rmse,
        t["ate_rmse"].as_f64().unwrap(),
        tol::EVAL_GOLDEN_REL,
        "ATE RMSE",
    );
    let k = scores.kitti.expect("path over 100 m");
    assert_eq!(k.segments as u64, t["kitti_segments"].as_u64().unwrap());
    close(
        k.t_err_percent,
        t["kitti_t_err_percent"].as_f64().unwrap(),
        tol::EVAL_GOLDEN_REL,
        "t_err",
    );
    close(
        k.r_err_deg_per_100m,
        t["kitti_r_err_deg_per_100m"].as_f64().unwrap(),
        tol::EVAL_GOLDEN_REL,
        "r_err",
    );
}

#[test]
fn sim3_recovers_a_known_similarity_exactly() {
    let truth = Se3::from_vec([1.0, -2.0, 0.5, 0.3, -0.2, 1.1]);
    let src: Vec<[f64; 3]> = (0..20)
        .map(|i| {
            let f = i as f64;
            [f.sin() * 3.0, (0.7 * f).cos(), 0.2 * f]
        })
        .collect();
    let dst: Vec<[f64; 3]> = src
        .iter()
        .map(|p| {
            let q = truth.apply(*p);
            let base = truth.t;
            [0, 1, 2].map(|k| base[k] + 2.5 * (q[k] - base[k]))
        })
        .collect();
    let sim = umeyama_sim3(&src, &dst).expect("alignment");
    assert!((sim.scale - 2.5).abs() < 1e-9, "scale {}", sim.scale);
    for (p, q) in src.iter().zip(&dst) {
        let a = sim.apply(*p);
        for k in 0..3 {
            assert!((a[k] - q[k]).abs() < 1e-9);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn ground_truth_against_itself_is_perfect_and_median_scaling_ignores_constants(
        seed in 0u64..1000, factor in 0.01f64..100.0
    ) {
        let (h, w) = (12usize, 20usize);
        let gt: Vec<f32> = crate::common::pseudo_random(h * w, seed)
            .iter()
            .map(|v| if *v < 0.2 { 0.0 } else { (1.0 + 70.0 * v) as f32 })
            .collect();
        let pred_noise: Vec<f32> = crate::common::pseudo_random(h * w, seed + 1)
            .iter()
            .zip(&gt)
            .map(|(n, g)| g.max(1.0) * (0.8 + 0.4 * *n as f32))
            .collect();
        let scaled: Vec<f32> = pred_noise.iter().map(|p| p * factor as f32).collect();
        let gm = [GroundTruthMap { height: h, width: w, values: &gt }];
        let opts = ProtocolOptions { protocol: Protocol::Synthetic, cap: 80.0, median_scaling: true };
        let gt_as_pred: Vec<f32> = gt.iter().map(|g| g.max(1.0)).collect();
        let own = score_predictions(
            &[PredictionMap { height: h, width: w, values: &gt_as_pred, disparity: false }],
            &gm,
            &opts,
        ).unwrap();
        prop_assert!(own.metrics.abs_rel.abs() < 1e-6);
        prop_assert!((own.metrics.a1 - 1.0).abs() < 1e-12);
        let a = score_predictions(&[PredictionMap { height: h, width: w, values: &pred_noise, disparity: false }], &gm, &opts).unwrap();
        let b = score_predictions(&[PredictionMap { height: h, width: w, values: &scaled, disparity: false }], &gm, &opts).unwrap();
        for (x, y) in a.metrics.values().iter().zip(b.metrics.values()) {
            prop_assert!((x - y).abs() < 1e-4 * x.abs().max(1.0), "{} vs {}", x, y);
        }
    }
}

#[test]
fn bad_predictions_are_errors_naming_the_index() {
    let gt = vec![10.0f32; 4];
    let gm = [
        GroundTruthMap {
            height: 2,
            width: 2,
            values: &gt,
        },
        GroundTruthMap {
            height: 2,
            width: 2,
            values: &gt,
        },
    ];
    let good = vec![5.0f32; 4];
    let nan = vec![5.0, f32::NAN, 5.0, 5.0];
    let opts = ProtocolOptions {
        protocol: Protocol::Synthetic,
        cap: 80.0,
        median_scaling: true,
    };
    let p = |v: &'static [f32]| PredictionMap {
        height: 2,
        width: 2,
        values: v,
        disparity: false,
    };
    let nan: &'static [f32] = Box::leak(nan.into_boxed_slice());
    let good: &'static [f32] = Box::leak(good.into_boxed_slice());
    let err = score_predictions(&[p(good), p(nan)], &gm, &opts)
        .unwrap_err()
        .to_string();
    assert!(err.contains("prediction 1") && err.contains("NaN"), "{err}");
    let err = score_predictions(&[p(good)], &gm, &opts)
        .unwrap_err()
        .to_string();
    assert!(err.contains("1 predictions for 2"), "{err}");
    let zeros = vec![0.0f32; 4];
    let gz = [GroundTruthMap {
        height: 2,
        width: 2,
        values: &zeros,
    }];
    let err = score_predictions(&[p(good)], &gz, &opts)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("ground truth 0") && err.contains("no valid pixel"),
        "{err}"
    );
}

#[test]
fn npy_round_trips_and_rejects_bad_files() {
    let dir = tempfile::tempdir().unwrap();
    let a = NpyArray {
        shape: vec![2, 3, 4],
        data: (0..24).map(|v| v as f32 * 0.5).collect(),
    };
    let path = dir.path().join("a.npy");
    a.write(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!((bytes.len() - 24 * 4) % 64, 0, "header padded to 64 bytes");
    assert_eq!(NpyArray::read(&path).unwrap(), a);
    std::fs::write(&path, b"not numpy").unwrap();
    let err = NpyArray::read(&path).unwrap_err().to_string();
    assert!(err.contains("a.npy") && err.contains("magic"), "{err}");
    let mut truncated = a.to_npy_bytes();
    truncated.truncate(truncated.len() - 4);
    std::fs::write(&path, &truncated).unwrap();
    let err = NpyArray::read(&path).unwrap_err().to_string();
    assert!(err.contains("needs 96 bytes"), "{err}");
    // A version-2 file cut inside its 4-byte header length is truncated, not "unsupported".
    std::fs::write(&path, b"\x93NUMPY\x02\x00\x10\x00").unwrap();
    let err = NpyArray::read(&path).unwrap_err().to_string();
    assert!(err.contains("a.npy") && err.contains("truncated"), "{err}");
}

#[test]
fn trajectories_round_trip_in_kitti_and_tum_and_bad_lines_name_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let poses: Vec<Se3> = (0..5)
        .map(|i| Se3::from_vec([i as f64, 0.1 * i as f64, 2.0, 0.01 * i as f64, 0.2, -0.1]))
        .collect();
    let t = Trajectory {
        poses: poses.clone(),
        timestamps: None,
    };
    for format in [TrajectoryFormat::Kitti, TrajectoryFormat::Tum] {
        let path = dir.path().join("t.txt");
        t.write(&path, format, 0.1).unwrap();
        let back = Trajectory::read(&path, None).unwrap();
        assert_eq!(back.poses.len(), 5);
        for (a, b) in back.poses.iter().zip(&poses) {
            for i in 0..3 {
                assert!((a.t[i] - b.t[i]).abs() < 1e-8);
                for j in 0..3 {
                    assert!((a.r[i][j] - b.r[i][j]).abs() < 1e-8, "{format:?}");
                }
            }
        }
    }
    let q = rotation_to_quaternion(&poses[3].r);
    let r = quaternion_to_rotation(q);
    assert!((r[0][1] - poses[3].r[0][1]).abs() < 1e-12);
    let path = dir.path().join("bad.txt");
    std::fs::write(&path, "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1\n").unwrap();
    let err = Trajectory::read(&path, None).unwrap_err().to_string();
    assert!(
        err.contains("bad.txt:2") && err.contains("12 numbers"),
        "{err}"
    );
    std::fs::write(&path, "1 0 0 x 0 1 0 0 0 0 1 0\n").unwrap();
    let err = Trajectory::read(&path, None).unwrap_err().to_string();
    assert!(err.contains("bad.txt:1") && err.contains("`x`"), "{err}");
    // Lines that parse but hold no pose, and TUM files out of time order, name their line.
    let id = "1 0 0 0 0 1 0 0 0 0 1 0\n";
    for (text, line, says) in [
        (
            format!("{id}0 0 0 0 0 0 0 0 0 0 0 0\n"),
            2,
            "not a rotation",
        ),
        (format!("{id}1 0 0 1e300 0 1 0 0 0 0 1 0\n"), 2, "beyond"),
        (
            "0.0 0 0 0 0 0 0 1\n0.2 1 0 0 0 0 0 1\n0.1 2 0 0 0 0 0 1\n".into(),
            3,
            "not after",
        ),
        (
            "0.0 0 0 0 0 0 0 1\n0.0 1 0 0 0 0 0 1\n".into(),
            2,
            "not after",
        ),
    ] {
        std::fs::write(&path, &text).unwrap();
        let err = Trajectory::read(&path, None).unwrap_err().to_string();
        assert!(
            err.contains(&format!("bad.txt:{line}")) && err.contains(says),
            "{text}: {err}"
        );
    }
    // A ground truth that never moves gives nothing to align to: refused, not ATE 0.
    let still = vec![Se3::identity(); 5];
    let err = cbwloss::eval::trajectory::score_trajectory(&still, &poses[..5])
        .unwrap_err()
        .to_string();
    assert!(err.contains("never moves"), "{err}");
}

/// A KITTI raw date folder whose velodyne frame maps to camera coordinates as
/// (x, y, z)_cam = (-y, -z, x)_velo, with f = 10, cx = 4.5, cy = 3.5 and a 6x10 image.
fn write_calibration(dir: &Path) {
    std::fs::write(
        dir.join("calib_cam_to_cam.txt"),
        "calib_time: 09-Jan-2012 13:57:47\ncorner_dist: 9.950000e-02\nS_rect_02: 1.000000e+01 6.000000e+00\n\
         R_rect_00: 1 0 0 0 1 0 0 0 1\nP_rect_02: 10 0 4.5 0 0 10 3.5 0 0 0 1 0\n",
    )
    .unwrap();
    std::fs::write(
        dir.join("calib_velo_to_cam.txt"),
        "calib_time: 15-Mar-2012 11:37:16\nR: 0 -1 0 0 0 -1 1 0 0\nT: 0 0 0\ndelta_f: 0 0\n",
    )
    .unwrap();
}

#[test]
fn velodyne_export_follows_the_reference_by_hand() {
    let dir = tempfile::tempdir().unwrap();
    write_calibration(dir.path());
    let proj = VeloProjection::from_calib_dir(dir.path()).unwrap();
    assert_eq!((proj.height, proj.width), (6, 10));
    let points: Vec<[f32; 4]> = vec![
        [5.0, 0.0, 0.0, 0.3],  // u 4.5, v 3.5 -> round half to even 4, 4 -> pixel (3, 3)
        [2.5, 0.0, 0.0, 0.3],  // same pixel, nearer: kept
        [-1.0, 0.0, 0.0, 0.3], // behind the sensor: dropped
        [5.0, -5.0, 0.0, 0.3], // u 14.5: outside
        [10.0, -1.0, 1.0, 0.3], // u 5.5 -> 6 -> 5, v 2.5 -> 2 -> 1: pixel (1, 5)
    ];
    let bin: Vec<u8> = points
        .iter()
        .flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes()))
        .collect();
    let path = dir.path().join("0000000000.bin");
    std::fs::write(&path, &bin).unwrap();
    let depth = proj.depth_map(&read_velodyne(&path).unwrap());
    let mut want = vec![0.0f32; 60];
    want[3 * 10 + 3] = 2.5;
    want[10 + 5] = 10.0;
    assert_eq!(depth, want);
    std::fs::write(&path, &bin[..bin.len() - 3]).unwrap();
    let err = read_velodyne(&path).unwrap_err().to_string();
    assert!(
        err.contains("0000000000.bin") && err.contains("16-byte"),
        "{err}"
    );
    std::fs::write(
        dir.path().join("calib_velo_to_cam.txt"),
        "R: 1 0 0\nT: 0 0 0\n",
    )
    .unwrap();
    let err = VeloProjection::from_calib_dir(dir.path())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("calib_velo_to_cam.txt") && err.contains("`R` has 3 numbers"),
        "{err}"
    );
}

#[test]
fn split_files_parse_and_bad_lines_name_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("test_files.txt");
    std::fs::write(&path, "2011_09_26/2011_09_26_drive_0002_sync 0000000069 l\n2011_09_26/2011_09_26_drive_0002_sync 42 r\n").unwrap();
    let s = read_split(&path).unwrap();
    assert_eq!(s.len(), 2);
    assert_eq!(
        (s[0].frame, s[0].side, s[0].date()),
        (69, 'l', "2011_09_26")
    );
    std::fs::write(&path, "2011_09_26/x 12 l\n2011_09_26/x twelve l\n").unwrap();
    let err = read_split(&path).unwrap_err().to_string();
    assert!(
        err.contains("test_files.txt:2") && err.contains("twelve"),
        "{err}"
    );
}

#[test]
fn flow_colour_wheel_and_feature_pca_follow_their_definitions() {
    use cbwloss::explain::{first_principal_component, flow_picture};
    // 1x3 flow: zero, the largest to the right (+u, hue 0 = red), half of it downwards (+v).
    let flow = [0.0, 2.0, 0.0, 0.0, 0.0, 1.0];
    let p = flow_picture(1, 3, &flow);
    assert_eq!(&p.rgb[0..3], &[255, 255, 255], "zero flow is white");
    assert_eq!(
        &p.rgb[3..6],
        &[255, 0, 0],
        "the largest rightward flow is saturated red"
    );
    assert!(
        p.rgb[6] < 255 && p.rgb[7] == 255,
        "downward flow is half-saturated yellow-green"
    );
    // Features varying along one direction of channel space: the first component recovers it.
    let (c, n) = (3usize, 5usize);
    let t = [0.0f32, 1.0, 2.0, 3.0, 4.0];
    let mut feats = vec![0.0f32; c * n];
    for i in 0..n {
        feats[i] = 2.0 * t[i];
        feats[n + i] = -t[i] + 7.0;
        feats[2 * n + i] = 0.5 * t[i];
    }
    let pc = first_principal_component(c, 1, n, &feats);
    let increasing = pc.windows(2).all(|w| w[1] > w[0]);
    let decreasing = pc.windows(2).all(|w| w[1] < w[0]);
    assert!(increasing || decreasing, "{pc:?}");
    assert!(pc.contains(&0.0) && pc.iter().any(|v| (*v - 1.0).abs() < 1e-6));
}

#[test]
fn camera_height_recovers_the_metric_scale_of_a_flat_road() {
    use cbwloss::{geometry::Intrinsics, infer::camera_height_scale};
    let (h, w) = (40usize, 60usize);
    let k = Intrinsics::new(50.0, 50.0, 30.0, 15.0);
    let height = 1.65;
    // A road plane 1.65 m below the camera: z = fy·H / (y - cy) below the horizon; sky above.
    // The prediction is the same up to a factor 0.1.
    let depth: Vec<f32> = (0..h * w)
        .map(|i| {
            let y = (i / w) as f64;
            if y > k.cy + 0.5 {
                (0.1 * k.fy * height / (y - k.cy)) as f32
            } else {
                100.0
            }
        })
        .collect();
    let s = camera_height_scale(&depth, h, w, &k, height).expect("road pixels");
    assert!((s - 10.0).abs() < 1e-3, "scale {s}");
    assert!(camera_height_scale(
        &vec![1.0; h * w],
        h,
        w,
        &Intrinsics::new(50.0, 50.0, 30.0, 45.0),
        1.65
    )
    .is_none());
}

#[test]
fn synthesized_backward_flow_samples_the_backward_flow_at_the_forward_target() {
    use cbwloss::explain::synthesized_backward_flow;
    let (h, w) = (3usize, 4usize);
    let n = h * w;
    // Forward: one pixel right; backward: one pixel left (consistent) everywhere.
    let fwd: Vec<f32> = (0..2 * n).map(|i| if i < n { 1.0 } else { 0.0 }).collect();
    let bwd: Vec<f32> = (0..2 * n).map(|i| if i < n { -1.0 } else { 0.0 }).collect();
    let s = synthesized_backward_flow(h, w, &fwd, &bwd);
    for y in 0..h {
        for x in 0..w {
            let want = if x + 1 < w { -1.0 } else { 0.0 }; // the last column maps outside
            assert_eq!(s[y * w + x], want, "({y}, {x})");
            assert_eq!(s[n + y * w + x], 0.0);
        }
    }
}

#[test]
fn a_moving_object_at_twice_its_distance_is_hidden_by_subset_scaling_but_not_by_image_scaling() {
    // 100 pixels at 10 m; the 10 "moving" ones predicted twice as far (relative) as the rest.
    let gt = vec![10.0f32; 100];
    let moving: Vec<bool> = (0..100).map(|i| i < 10).collect();
    let pred: Vec<f32> = (0..100).map(|i| if i < 10 { 2.0 } else { 1.0 }).collect();
    let opts = DepthEvalOptions {
        max_depth: 80.0,
        min_depth: 1e-3,
        median_scaling: true,
    };
    let mut own = DepthMetricsAccumulator::default();
    own.add(&gt, &pred, Some(&moving), &opts, 0)
        .expect("scores");
    let unscaled = DepthEvalOptions {
        median_scaling: false,
        ..opts
    };
    let mut whole = DepthMetricsAccumulator::default();
    let scaled = image_scaled(&gt, &pred, &opts);
    whole
        .add(&gt, &scaled, Some(&moving), &unscaled, 0)
        .expect("scores");
    let own = own.mean().expect("one image").abs_rel;
    let whole = whole.mean().expect("one image").abs_rel;
    assert!(own.abs() < 1e-9, "the subset's own scale hides it: {own}");
    assert!(
        (whole - 1.0).abs() < 1e-6,
        "at the image's scale it is 100 % off: {whole}"
    );
}

#[test]
fn the_demos_verdict_says_which_baseline_the_model_beats_and_by_how_much() {
    use cbwloss::{
        demo::verdict,
        eval::{split::AteScores, DepthMetrics},
    };
    let depth = |abs_rel, rmse| {
        Some(DepthMetrics {
            abs_rel,
            rmse,
            ..Default::default()
        })
    };
    let ate = |mean| AteScores {
        mean,
        std: 0.0,
        snippets: 10,
    };
    // Issue 42's demo: loses to the prior on both depth errors, and to mean odometry.
    let v = verdict(
        depth(0.2303, 6.747),
        depth(0.2261, 5.617),
        &ate(0.0438),
        &ate(0.0141),
        "`cbw demo --recipe long-run`",
    );
    assert!(
        v.starts_with("**Verdict:** depth loses to the per-pixel prior"),
        "{v}"
    );
    assert!(
        v.contains("AbsRel 0.2303 against 0.2261, 1.9 % higher"),
        "{v}"
    );
    assert!(v.contains("RMSE 6.747 against 5.617, 20.1 % higher"), "{v}");
    assert!(
        v.contains("pose loses to mean odometry (ATE 0.0438 against 0.0141"),
        "{v}"
    );
    assert!(
        v.ends_with("For a longer training: `cbw demo --recipe long-run`."),
        "{v}"
    );
    // Issue 15's long run on its world: beats the prior on both, and mean odometry.
    let v = verdict(
        depth(0.1962, 5.0),
        depth(0.2261, 5.617),
        &ate(0.0120),
        &ate(0.0141),
        "x",
    );
    assert!(
        v.contains("depth beats the per-pixel prior (AbsRel 0.1962 against 0.2261, 13.2 % lower"),
        "{v}"
    );
    assert!(v.contains("pose beats mean odometry"), "{v}");
    // One error better and one worse is neither.
    let v = verdict(
        depth(0.20, 6.0),
        depth(0.2261, 5.617),
        &ate(0.01),
        &ate(0.02),
        "x",
    );
    assert!(v.contains("depth splits with the per-pixel prior"), "{v}");
    assert!(v.contains("ATE 0.0100 against 0.0200, 50.0 % lower"), "{v}");
    // Far off: a ratio, not thousands of per cent.
    let v = verdict(
        depth(0.44, 12.4),
        depth(0.2261, 5.617),
        &ate(0.7567),
        &ate(0.0141),
        "x",
    );
    assert!(
        v.contains("ATE 0.7567 against 0.0141, 53.7 times as high"),
        "{v}"
    );
    let none = AteScores {
        mean: 0.0,
        std: 0.0,
        snippets: 0,
    };
    let v = verdict(None, None, &none, &none, "x");
    assert!(
        v.contains("depth was not scored") && v.contains("pose was not scored"),
        "{v}"
    );
}

#[test]
fn mean_odometry_is_exact_at_constant_speed_and_turn_rate_and_not_when_braking() {
    // Camera-to-world poses chained from one step: the mean step is that step, so the
    // reference reproduces the trajectory (ATE 0 up to rounding).
    let step = Se3::from_vec([0.02, -0.01, 1.1, 0.0, 0.03, 0.0]);
    let mut arc = vec![Se3::identity()];
    for _ in 0..20 {
        let last = *arc.last().expect("a pose");
        arc.push(last.compose(&step.inverse()));
    }
    let exact = own_mean_odometry_ate(&arc).expect("poses");
    assert_eq!(exact.snippets, 17);
    assert!(exact.mean < 1e-9, "constant motion: {exact:?}");
    // Braking from 1.5 to 0.1 m a frame: a constant speed misses the shape of every snippet.
    let braking: Vec<Se3> = (0..21)
        .map(|i| {
            let s = (1.5 * i as f64 - 0.035 * (i * i) as f64).max(0.0);
            Se3::from_vec([0.0, 0.0, s, 0.0, 0.0, 0.0])
        })
        .collect();
    let off = own_mean_odometry_ate(&braking).expect("poses");
    assert!(off.mean > 1e-3, "braking: {off:?}");
    let mean = mean_step(&steps_of(&arc)).expect("steps").to_vec();
    for (m, s) in mean.iter().zip(step.to_vec()) {
        assert!((m - s).abs() < 1e-9, "mean step {mean:?} against {step:?}");
    }
    assert!(own_mean_odometry_ate(&arc[..1]).is_none());
}
