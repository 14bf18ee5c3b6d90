//! Real-data readers in the official layouts (built in a temp dir), augmentation that keeps the
//! geometry right, and `data check` reporting every problem.

use std::path::Path;

use cbwloss::{
    data::{
        augment::{AugmentConfig, SnippetAugment},
        check::{check, CheckOptions},
        datasets::{self, non_static_frames, DatasetKind, OpenOptions},
        image_io,
        synthetic::{kitti_like_intrinsics, Scene, SceneParams},
        SnippetDataset,
    },
    geometry::{bilinear_sample, camera_flow_warp, pose_vec_to_mat, Intrinsics, Se3},
    losses::photometric::photometric_error,
};

use crate::common::*;

/// `calib_cam_to_cam.txt` of KITTI raw's 2011_09_26 (the entries the readers use, in the real
/// format: a `calib_time` line, then `key: numbers`).
const CALIB_CAM_0926: &str = "calib_time: 09-Jan-2012 13:57:47
corner_dist: 9.950000e-02
S_rect_00: 1.242000e+03 3.750000e+02
R_rect_00: 9.999239e-01 9.837760e-03 -7.445048e-03 -9.869795e-03 9.999421e-01 -4.278459e-03 7.402527e-03 4.351614e-03 9.999631e-01
P_rect_00: 7.215377e+02 0.000000e+00 6.095593e+02 0.000000e+00 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
S_rect_02: 1.242000e+03 3.750000e+02
R_rect_02: 9.998817e-01 1.511453e-02 -2.841595e-03 -1.511724e-02 9.998853e-01 -9.338510e-04 2.827154e-03 9.766976e-04 9.999955e-01
P_rect_02: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03
";

const CALIB_VELO_0926: &str = "calib_time: 15-Mar-2012 11:37:16
R: 7.533745e-03 -9.999714e-01 -6.166020e-04 1.480249e-02 7.280733e-04 -9.998902e-01 9.998621e-01 7.523790e-03 1.480755e-02
T: -4.069766e-03 -7.631618e-02 -2.717806e-01
delta_f: 0.000000e+00 0.000000e+00
delta_c: 0.000000e+00 0.000000e+00
";

/// A textured frame that changes with `i` (so frames are not static).
fn write_frame(path: &Path, h: usize, w: usize, i: usize) {
    let mut rgb = Vec::with_capacity(h * w * 3);
    for y in 0..h {
        for x in 0..w {
            let v = ((x + 7 * i) / 8 + y / 8) % 2;
            rgb.extend([
                (40 + 150 * v) as u8,
                ((x * 3 + i * 11) % 256) as u8,
                (y % 256) as u8,
            ]);
        }
    }
    std::fs::create_dir_all(path.parent().expect("parent")).expect("mkdir");
    image_io::write_rgb8(path, h, w, &rgb).expect("png");
}

/// ROOT/2011_09_26/{calib files, drive_0001 (5 frames + velodyne), drive_0002 (4 frames)}.
fn kitti_raw(root: &Path) {
    let date = root.join("2011_09_26");
    std::fs::create_dir_all(&date).expect("mkdir");
    std::fs::write(date.join("calib_cam_to_cam.txt"), CALIB_CAM_0926).expect("calib");
    std::fs::write(date.join("calib_velo_to_cam.txt"), CALIB_VELO_0926).expect("calib");
    for (drive, n) in [("0001", 5), ("0002", 4)] {
        let d = date.join(format!("2011_09_26_drive_{drive}_sync"));
        for i in 0..n {
            write_frame(&d.join(format!("image_02/data/{i:010}.png")), 375, 1242, i);
        }
        let velo = d.join("velodyne_points/data");
        std::fs::create_dir_all(&velo).expect("mkdir");
        let pts: Vec<u8> = [[10.0f32, 0.5, -1.0, 0.3], [20.0, -2.0, 0.0, 0.9]]
            .iter()
            .flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes()))
            .collect();
        std::fs::write(velo.join("0000000000.bin"), pts).expect("bin");
    }
}

#[test]
fn kitti_raw_intrinsics_at_256x832_match_the_2011_09_26_calibration() {
    let tmp = tempfile::tempdir().expect("tempdir");
    kitti_raw(tmp.path());
    let split = tmp.path().join("test_files.txt");
    std::fs::write(
        &split,
        "2011_09_26/2011_09_26_drive_0002_sync 0000000001 l\n",
    )
    .expect("split");
    let opts = OpenOptions {
        split_file: Some(split),
        val_every: 0,
        ..OpenOptions::default()
    };
    let splits = datasets::open(DatasetKind::KittiRaw, tmp.path(), &opts).expect("opens");
    // The drive named in the test split is held out of training (Zhou's rule).
    assert_eq!(splits.train.len(), 1);
    assert_eq!(splits.test.len(), 1);
    assert!(splits.test[0].dir.ends_with("2011_09_26_drive_0002_sync"));
    assert_eq!(splits.train[0].frames.len(), 5);
    assert_eq!(splits.train[0].size, (375, 1242));
    let ds = SnippetDataset::new(splits.train, 3, 256, 832).expect("snippets");
    let k = ds.intrinsics_at_training_size(0);
    for (got, want, name) in [
        (k.fx, 483.35, "fx"),
        (k.cx, 408.34, "cx"),
        (k.fy, 492.57, "fy"),
        (k.cy, 118.00, "cy"),
    ] {
        assert!(
            (got - want).abs() <= 0.01,
            "{name} = {got}, expected {want}"
        );
    }
    // Frames are resized to the training size when loaded.
    let batch = ds.load(&[0]).expect("loads");
    assert_eq!(batch.frames[0].len(), 3 * 256 * 832);
    assert_eq!(batch.intrinsics[0], k);
}

#[test]
fn kitti_odometry_trains_on_00_to_08_and_tests_on_09_10() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let root = tmp.path();
    let p2 = "7.070912e+02 0.000000e+00 6.018873e+02 4.688783e+01 0.000000e+00 7.070912e+02 \
              1.831104e+02 1.178601e-01 0.000000e+00 0.000000e+00 1.000000e+00 6.203223e-03";
    for (seq, n) in [("00", 4), ("09", 3)] {
        let d = root.join("sequences").join(seq);
        // KITTI's own frame size: its calibration must fit the frames (a principal point at
        // x = 602 is refused for a small image).
        for i in 0..n {
            write_frame(&d.join(format!("image_2/{i:06}.png")), 376, 1241, i);
        }
        let zeros = "1 0 0 0 0 1 0 0 0 0 1 0";
        std::fs::write(
            d.join("calib.txt"),
            format!("P0: {zeros}\nP1: {zeros}\nP2: {p2}\nP3: {p2}\nTr: {zeros}\n"),
        )
        .expect("calib");
        let poses: String = (0..n)
            .map(|i| format!("1 0 0 0 0 1 0 0 0 0 1 {}\n", i as f64 * 0.8))
            .collect();
        std::fs::create_dir_all(root.join("poses")).expect("mkdir");
        std::fs::write(root.join("poses").join(format!("{seq}.txt")), poses).expect("poses");
    }
    let splits =
        datasets::open(DatasetKind::KittiOdom, root, &OpenOptions::default()).expect("opens");
    assert_eq!(splits.train.len(), 1);
    assert_eq!(splits.test.len(), 1);
    let train = &splits.train[0];
    assert!(train.dir.ends_with("00"));
    assert_eq!(
        train.intrinsics,
        Intrinsics::new(707.0912, 707.0912, 601.8873, 183.1104)
    );
    assert_eq!(train.poses.as_ref().map(Vec::len), Some(4));
    assert_eq!(splits.test[0].poses.as_ref().map(Vec::len), Some(3));
    // A pose file that does not match the frames is refused by name.
    std::fs::write(root.join("poses/00.txt"), "1 0 0 0 0 1 0 0 0 0 1 0\n").expect("poses");
    let err = datasets::open(DatasetKind::KittiOdom, root, &OpenOptions::default())
        .expect_err("mismatch")
        .to_string();
    assert!(err.contains("00.txt") && err.contains("1 poses"), "{err}");
}

#[test]
fn a_folder_takes_cam_txt_or_normalised_intrinsics_json_and_drops_static_frames() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let d = tmp.path().join("clip");
    // Frames 2 and 3 repeat frame 1: the camera stood still.
    for (name, i) in [
        ("000.png", 0),
        ("001.png", 1),
        ("002.png", 1),
        ("003.png", 1),
        ("004.png", 2),
    ] {
        write_frame(&d.join(name), 64, 160, i);
    }
    std::fs::write(
        d.join("intrinsics.json"),
        r#"{"K": [[0.58, 0, 0.5, 0], [0, 1.92, 0.5, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}"#,
    )
    .expect("json");
    let splits = datasets::open(DatasetKind::Folder, &d, &OpenOptions::default()).expect("opens");
    let s = &splits.train[0];
    assert_eq!(
        s.intrinsics,
        Intrinsics::new(0.58 * 160.0, 1.92 * 64.0, 80.0, 32.0)
    );
    let names: Vec<String> = s
        .frames
        .iter()
        .map(|f| f.file_name().expect("name").to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, ["000.png", "001.png", "004.png"]);
    assert_eq!(non_static_frames(&s.frames, 0.0).expect("all").len(), 3);
    // cam.txt (pixels) wins over the JSON.
    std::fs::write(d.join("cam.txt"), "100 0 80\n0 100 32\n0 0 1\n").expect("cam");
    let splits = datasets::open(DatasetKind::Folder, &d, &OpenOptions::default()).expect("opens");
    assert_eq!(
        splits.train[0].intrinsics,
        Intrinsics::new(100.0, 100.0, 80.0, 32.0)
    );
    // A matrix in pixels passed as normalised K is refused with a hint.
    std::fs::remove_file(d.join("cam.txt")).expect("rm");
    std::fs::write(
        d.join("intrinsics.json"),
        r#"{"K": [[92.8, 0, 80], [0, 122.9, 32], [0, 0, 1]]}"#,
    )
    .expect("json");
    let err = datasets::open(DatasetKind::Folder, &d, &OpenOptions::default())
        .expect_err("pixels")
        .to_string();
    assert!(
        err.contains("intrinsics.json") && err.contains("cam.txt"),
        "{err}"
    );
}

#[test]
fn a_corrupt_png_a_missing_frame_and_a_bad_calibration_line_are_all_reported_by_check() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let root = tmp.path();
    kitti_raw(root);
    let date = root.join("2011_09_26");
    let d1 = date.join("2011_09_26_drive_0001_sync/image_02/data");
    // Truncated: the header (size) still reads, the pixels do not.
    let png = d1.join("0000000003.png");
    let bytes = std::fs::read(&png).expect("png");
    std::fs::write(&png, &bytes[..200]).expect("corrupt");
    std::fs::remove_file(date.join("2011_09_26_drive_0002_sync/image_02/data/0000000002.png"))
        .expect("rm");
    let calib = CALIB_CAM_0926.replace(
        "S_rect_02: 1.242000e+03 3.750000e+02",
        "S_rect_02: 1.242000e+03 abc",
    );
    std::fs::write(date.join("calib_cam_to_cam.txt"), calib).expect("calib");
    let split = root.join("split.txt");
    std::fs::write(
        &split,
        "2011_09_26/2011_09_26_drive_0001_sync 0000000000 l\n\
         2011_09_26/2011_09_26_drive_0001_sync 0000000002 l\n\
         2011_09_26/2011_09_26_drive_0009_sync 0000000002 l\n",
    )
    .expect("split");
    let opts = CheckOptions {
        snippet_length: 3,
        split_file: Some(split),
        decode: true,
        ..CheckOptions::default()
    };
    let report = check(DatasetKind::KittiRaw, root, &opts, &|_| {});
    let lines: Vec<String> = report.problems.iter().map(|p| p.to_string()).collect();
    let has = |needle: &str| lines.iter().any(|l| l.contains(needle));
    assert!(
        has("calib_cam_to_cam.txt:6:"),
        "calibration line named: {lines:#?}"
    );
    assert!(
        has("0000000003.png: cannot read image"),
        "corrupt PNG: {lines:#?}"
    );
    assert!(
        has("0000000002.png: missing frame"),
        "missing frame: {lines:#?}"
    );
    assert!(
        has("split.txt:1:") && has("crosses the boundary"),
        "boundary: {lines:#?}"
    );
    assert!(
        has("split.txt:3:") && has("drive_0009"),
        "unknown drive: {lines:#?}"
    );
    assert!(
        !has("split.txt:2:"),
        "a good entry is not reported: {lines:#?}"
    );
    assert_eq!(report.sequences, 2);
    assert_eq!(report.frames, 8);

    // The readers stop at the first problem with an error naming the file (and line).
    let err = datasets::open(DatasetKind::KittiRaw, root, &OpenOptions::default())
        .expect_err("bad calibration")
        .to_string();
    assert!(err.contains("calib_cam_to_cam.txt:6:"), "{err}");
    std::fs::write(date.join("calib_cam_to_cam.txt"), CALIB_CAM_0926).expect("calib");
    let opts = OpenOptions {
        static_threshold: 0.0,
        ..OpenOptions::default()
    };
    let splits = datasets::open(DatasetKind::KittiRaw, root, &opts).expect("opens");
    let ds = SnippetDataset::new(splits.train, 3, 64, 192).expect("headers are fine");
    let err = ds.load(&[1]).expect_err("corrupt").to_string();
    assert!(err.contains("0000000003.png"), "{err}");

    // A clean dataset checks clean.
    let clean = tempfile::tempdir().expect("tempdir");
    kitti_raw(clean.path());
    let report = check(
        DatasetKind::KittiRaw,
        clean.path(),
        &CheckOptions::default(),
        &|_| {},
    );
    assert!(report.is_ok(), "{:#?}", report.problems);
    assert_eq!(report.snippets, 3 + 2);
}

/// Static-pixel photometric errors of warping `i_ref` into `i_tgt` with ground truth.
fn static_warp_errors(
    i_tgt: &[f32],
    i_ref: &[f32],
    depth: &[f32],
    moving: &[u8],
    k: &Intrinsics,
    tgt_to_ref: &Se3,
    (h, w): (usize, usize),
) -> Vec<f64> {
    let d: Vec<f32> = depth
        .iter()
        .map(|v| if *v > 0.0 { *v } else { 1000.0 })
        .collect();
    let (kt, ki) = Intrinsics::batch_tensors::<B>(&[*k], &dev());
    let pose = pose_vec_to_mat(tensor(
        tgt_to_ref.to_vec().map(|v| v as f32).to_vec(),
        [1, 6],
    ));
    let warp = camera_flow_warp(tensor(d, [1, 1, h, w]), kt, ki, pose);
    let synth = bilinear_sample(tensor(i_ref.to_vec(), [1, 3, h, w]), warp.pixels);
    let err = to_vec(photometric_error(
        tensor(i_tgt.to_vec(), [1, 3, h, w]),
        synth,
    ));
    let valid = to_vec(warp.valid);
    (0..h * w)
        .filter(|&i| {
            let (x, y) = (i % w, i / w);
            moving[i] == 0
                && depth[i] > 0.0
                && valid[i] == 1.0
                && x > 2
                && x < w - 3
                && y > 2
                && y < h - 3
        })
        .map(|i| err[i])
        .collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn augmented_snippets_still_warp_onto_their_target_with_the_updated_intrinsics() {
    let (h, w) = (96, 320);
    let k = kitti_like_intrinsics(h, w);
    let scene = Scene::generate(SceneParams {
        frames: 3,
        seed: 21,
        world: Default::default(),
    });
    let (tgt, refr) = (scene.render(1, &k, h, w), scene.render(2, &k, h, w));
    let tgt_to_ref = scene.camera_to_world[2]
        .inverse()
        .compose(&scene.camera_to_world[1]);
    let plain = median(static_warp_errors(
        &tgt.planar_rgb(),
        &refr.planar_rgb(),
        &tgt.depth,
        &tgt.moving,
        &k,
        &tgt_to_ref,
        (h, w),
    ));
    let cfg = AugmentConfig {
        jitter_probability: 0.0,
        ..AugmentConfig::default()
    };
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(3);
    let mut augs: Vec<SnippetAugment> = (0..3).map(|_| cfg.sample(&mut rng, h, w)).collect();
    augs.push(SnippetAugment {
        scale: 1.15,
        crop_x: 0.15 * w as f64,
        crop_y: 0.0,
        flip: true,
        jitter: None,
    });
    for a in augs {
        let t = a.warp_planar(tgt.planar_rgb(), 3, h, w);
        let r = a.warp_planar(refr.planar_rgb(), 3, h, w);
        let d = a.warp_nearest(&tgt.depth, h, w);
        let m = a.warp_nearest(&tgt.moving, h, w);
        let errs = static_warp_errors(
            &t,
            &r,
            &d,
            &m,
            &a.intrinsics(&k, w),
            &a.pose(&tgt_to_ref),
            (h, w),
        );
        assert!(errs.len() > 5_000, "{a:?}: {} static pixels", errs.len());
        let med = median(errs);
        eprintln!("augmented {a:?}: median {med:.4} (un-augmented {plain:.4})");
        // The same bound as the un-augmented oracle test, and close to its value here.
        assert!(
            med < 0.02 && med < 2.0 * plain + 0.002,
            "{a:?}: median {med} vs {plain} without"
        );
        // Control: with the un-updated intrinsics the warp does not fit.
        if a.crop_x == 0.15 * w as f64 {
            let wrong = median(static_warp_errors(
                &t,
                &r,
                &d,
                &m,
                &k,
                &a.pose(&tgt_to_ref),
                (h, w),
            ));
            eprintln!("with the original intrinsics: median {wrong:.4}");
            assert!(
                wrong > 2.0 * med,
                "{a:?}: original intrinsics {wrong} vs {med}"
            );
        }
    }
}

#[test]
fn colour_jitter_reaches_the_networks_only() {
    let tmp = tempfile::tempdir().expect("tempdir");
    tiny_world(tmp.path(), 4);
    let splits =
        datasets::open(DatasetKind::Synthetic, tmp.path(), &OpenOptions::default()).expect("opens");
    let ds = SnippetDataset::new(splits.train, 3, 64, 128).expect("snippets");
    let jitter_only = AugmentConfig {
        max_scale: 1.0,
        flip: false,
        jitter_probability: 1.0,
        ..AugmentConfig::default()
    };
    let clean = ds.load(&[0]).expect("clean");
    let aug = ds.load_augmented(&[0], &jitter_only, 7).expect("augmented");
    assert_eq!(aug.frames, clean.frames, "the losses see the clean frames");
    let net = aug.net_frames.as_ref().expect("jittered copy");
    let diff = max_abs_diff(
        &net[0].iter().map(|v| *v as f64).collect::<Vec<_>>(),
        &clean.frames[0]
            .iter()
            .map(|v| *v as f64)
            .collect::<Vec<_>>(),
    );
    assert!(diff > 0.01, "the networks see jittered frames ({diff})");
    assert!(clean.net_frames.is_none());
    // Same seed, same batch.
    let again = ds.load_augmented(&[0], &jitter_only, 7).expect("again");
    assert_eq!(again.net_frames, aug.net_frames);
    // Geometric augmentation moves the intrinsics and mirrors the ground-truth poses.
    let geo = AugmentConfig {
        jitter_probability: 0.0,
        ..AugmentConfig::default()
    };
    let b = ds.load_augmented(&[0, 1], &geo, 11).expect("geo");
    assert!(b.intrinsics.iter().any(|k| *k != clean.intrinsics[0]));
    assert!(b.gt_depth.is_some() && b.gt_tgt_to_ref.is_some());
}

/// A KITTI odometry sequence with only the grey cameras (`image_0`, `image_1`; `calib.txt`
/// with `P0` and `P1` alone), as many odometry users have it.
fn kitti_odom_grey(root: &Path, n: usize) {
    let d = root.join("sequences").join("04");
    for i in 0..n {
        for cam in ["image_0", "image_1"] {
            let grey = image::GrayImage::from_fn(1241, 376, |x, y| {
                image::Luma([(((x as usize + 7 * i) / 8 + y as usize / 8) % 2 * 150 + 40) as u8])
            });
            let path = d.join(cam).join(format!("{i:06}.png"));
            std::fs::create_dir_all(path.parent().expect("parent")).expect("mkdir");
            grey.save(&path).expect("png");
        }
    }
    std::fs::write(
        d.join("calib.txt"),
        "P0: 7.070912e+02 0 6.018873e+02 0 0 7.070912e+02 1.831104e+02 0 0 0 1 0\n\
         P1: 7.000000e+02 0 6.000000e+02 -3.798145e+02 0 7.000000e+02 1.800000e+02 0 0 0 1 0\n",
    )
    .expect("calib");
}

#[test]
fn kitti_odometry_without_colour_cameras_reads_the_left_grey_camera_as_three_equal_channels() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let root = tmp.path();
    kitti_odom_grey(root, 3);
    let every_frame = OpenOptions {
        static_threshold: 0.0,
        ..OpenOptions::default()
    };
    let splits = datasets::open(DatasetKind::KittiOdom, root, &every_frame).expect("opens");
    let seq = &splits.train[0];
    assert!(seq.frames[0].to_string_lossy().contains("image_0"));
    // P0's intrinsics, not P2's (which this calib.txt does not have).
    assert_eq!(
        seq.intrinsics,
        Intrinsics::new(707.0912, 707.0912, 601.8873, 183.1104)
    );
    let ds = SnippetDataset::new(splits.train.clone(), 3, 64, 192).expect("snippets");
    let batch = ds.load(&[0]).expect("loads");
    let px = 64 * 192;
    let target = &batch.frames[1];
    assert_eq!(target.len(), 3 * px);
    assert_eq!(&target[..px], &target[px..2 * px], "green = red");
    assert_eq!(&target[..px], &target[2 * px..], "blue = red");
    // The right grey camera by name, with P1.
    let right = OpenOptions {
        camera: "image_1".into(),
        ..every_frame.clone()
    };
    let splits = datasets::open(DatasetKind::KittiOdom, root, &right).expect("opens");
    assert!(splits.train[0].frames[0]
        .to_string_lossy()
        .contains("image_1"));
    assert_eq!(splits.train[0].intrinsics.fx, 700.0);
    // A camera KITTI odometry does not have is refused by name; so is a missing one.
    for (camera, expected) in [
        ("CAMERA_05", "not a KITTI odometry camera"),
        ("image_2", "no image_2 folder"),
    ] {
        let opts = OpenOptions {
            camera: camera.into(),
            ..OpenOptions::default()
        };
        let err = datasets::open(DatasetKind::KittiOdom, root, &opts)
            .expect_err(camera)
            .to_string();
        assert!(err.contains(expected), "{camera}: {err}");
    }
    // `data check` finds the grey camera too.
    let report = check(
        DatasetKind::KittiOdom,
        root,
        &CheckOptions::default(),
        &|_| {},
    );
    assert!(report.problems.is_empty(), "{:?}", report.problems);
    assert_eq!(report.sequences, 1);
}

/// `DATE/DRIVE FRAME l` lines for `frames` of drive `drive` of 2011_09_26.
fn split_lines(drive: &str, frames: impl IntoIterator<Item = usize>) -> String {
    frames
        .into_iter()
        .map(|i| format!("2011_09_26/2011_09_26_drive_{drive}_sync {i} l\n"))
        .collect()
}

#[test]
fn kitti_raw_train_and_val_splits_choose_the_frames_and_never_bridge_a_gap() {
    let tmp = tempfile::tempdir().expect("tempdir");
    kitti_raw(tmp.path());
    let train = tmp.path().join("train_files.txt");
    let val = tmp.path().join("val_files.txt");
    // Drive 0001 has frames 0-4: train on 0, 1, 3, 4 (a gap at 2); validate on 4 (which wins).
    std::fs::write(&train, split_lines("0001", [0, 1, 3, 4])).expect("split");
    std::fs::write(&val, split_lines("0001", [4])).expect("split");
    let opts = OpenOptions {
        train_split: Some(train.clone()),
        val_split: Some(val.clone()),
        val_every: 0,
        ..OpenOptions::default()
    };
    let splits = datasets::open(DatasetKind::KittiRaw, tmp.path(), &opts).expect("opens");
    let names: Vec<Vec<String>> = splits
        .train
        .iter()
        .map(|s| {
            s.frames
                .iter()
                .map(|f| f.file_stem().unwrap().to_string_lossy().into_owned())
                .collect()
        })
        .collect();
    // Drive 0002 is not listed: not trained on. The gap at 2 splits 0001 in two runs, and the
    // validation frame 4 is left out.
    assert_eq!(
        names,
        vec![
            vec!["0000000000".to_string(), "0000000001".to_string()],
            vec!["0000000003".to_string()],
        ]
    );
    // Without a train split every frame but the validation ones trains.
    let opts = OpenOptions {
        val_split: Some(val),
        val_every: 0,
        ..OpenOptions::default()
    };
    let splits = datasets::open(DatasetKind::KittiRaw, tmp.path(), &opts).expect("opens");
    let lens: Vec<usize> = splits.train.iter().map(|s| s.frames.len()).collect();
    assert_eq!(lens, vec![4, 4]);
    // A drive that is not there is an error naming the split file's line.
    std::fs::write(&train, split_lines("0001", [0]) + &split_lines("0009", [1])).expect("split");
    let opts = OpenOptions {
        train_split: Some(train),
        ..OpenOptions::default()
    };
    let err = datasets::open(DatasetKind::KittiRaw, tmp.path(), &opts)
        .expect_err("missing drive")
        .to_string();
    assert!(err.contains("train_files.txt:2:"), "{err}");
    assert!(err.contains("2011_09_26_drive_0009_sync"), "{err}");
}

#[test]
fn a_frame_stride_of_two_spaces_the_snippet_frames_two_apart() {
    let tmp = tempfile::tempdir().expect("tempdir");
    kitti_raw(tmp.path());
    let opts = OpenOptions {
        val_every: 0,
        ..OpenOptions::default()
    };
    let splits = datasets::open(DatasetKind::KittiRaw, tmp.path(), &opts).expect("opens");
    // Drives of 5 and 4 frames: a 3-frame snippet of stride 2 spans 5 frames, so only the
    // first drive has one, frames 0, 2, 4.
    let ds = SnippetDataset::with_stride(splits.train.clone(), 3, 2, 64, 192).expect("snippets");
    let frames: Vec<(usize, Vec<usize>)> = ds
        .snippets
        .iter()
        .map(|s| (s.sequence, s.frames.clone()))
        .collect();
    assert_eq!(frames, vec![(0, vec![0, 2, 4])]);
    let err = SnippetDataset::with_stride(splits.train, 5, 2, 64, 192)
        .expect_err("too short")
        .to_string();
    assert!(err.contains("stride 2"), "{err}");
}

#[test]
fn training_with_a_val_split_logs_its_lidar_scores_and_the_eval_loop_gives_the_same() {
    use cbwloss::{
        eval::{
            kitti_lidar::LidarSplit,
            protocol::{Protocol, ProtocolOptions},
        },
        train::{metrics_log::LogRecord, metrics_log::MetricsLog, NoopObserver, Trainer},
    };
    let tmp = tempfile::tempdir().expect("tempdir");
    let raw = tmp.path().join("raw");
    kitti_raw(&raw);
    let train = tmp.path().join("train_files.txt");
    let val = tmp.path().join("val_files.txt");
    std::fs::write(&train, split_lines("0001", 1..5)).expect("split");
    // Frame 0 is the one with a velodyne scan.
    std::fs::write(&val, split_lines("0001", [0])).expect("split");
    let mut c = tiny_config(&raw, 2);
    c.data.dataset = DatasetKind::KittiRaw;
    c.data.height = 64;
    c.data.width = 192;
    c.data.train_split = Some(train);
    c.data.val_split = Some(val.clone());
    c.train.val_lidar_every = 1;
    c.train.tensorboard = false;
    let run = tmp.path().join("run");
    let mut trainer = Trainer::<B>::new(c, &run, dev(), false).expect("trainer");
    trainer
        .run(&std::sync::atomic::AtomicBool::new(false), &NoopObserver)
        .expect("trains");
    let lidar: Vec<(usize, f64, usize)> = MetricsLog::read(&run.join("metrics.jsonl"))
        .expect("log")
        .into_iter()
        .filter_map(|r| match r {
            LogRecord::Lidar {
                step,
                protocol,
                scores,
            } => {
                assert_eq!(protocol, Protocol::Eigen);
                Some((step, scores.metrics.abs_rel, scores.images))
            }
            _ => None,
        })
        .collect();
    assert_eq!(lidar.iter().map(|l| l.0).collect::<Vec<_>>(), vec![1, 2]);
    assert!(
        lidar.iter().all(|l| l.1.is_finite() && l.2 == 1),
        "{lidar:?}"
    );
    assert!(run.join("pictures/loss.png").exists());
    // `cbw eval depth --checkpoint` runs the same loop on the final weights.
    let model = trainer.evaluation_model().expect("model");
    let split = LidarSplit::load(&raw, &val, (64, 192), None).expect("loads");
    let opts = ProtocolOptions {
        protocol: Protocol::Eigen,
        cap: 80.0,
        median_scaling: true,
    };
    let inner = burn::module::AutodiffModule::valid(&model);
    let scores = split.score(&inner.depth, &dev(), &opts).expect("scores");
    assert_eq!(scores.metrics.abs_rel, lidar[1].1);
    // A frame without its scan is an error naming the split line.
    std::fs::write(&val, split_lines("0001", [0, 3])).expect("split");
    let err = LidarSplit::load(&raw, &val, (64, 192), None)
        .expect_err("no scan")
        .to_string();
    assert!(
        err.contains("val_files.txt line 2") && err.contains("0000000003.bin"),
        "{err}"
    );
}

#[test]
fn the_motion_stride_is_the_smallest_whose_median_grey_difference_reaches_the_target() {
    let tmp = tempfile::tempdir().expect("tempdir");
    // Frame i is a flat grey of level 10·i: frames k apart differ by 10·k/255.
    let frames: Vec<std::path::PathBuf> = (0..12)
        .map(|i| {
            let p = tmp.path().join(format!("{i:03}.png"));
            let v = (10 * i) as u8;
            image_io::write_rgb8(&p, 16, 16, &[v; 16 * 16 * 3]).expect("png");
            p
        })
        .collect();
    let stride = |target: f64, max: usize| datasets::motion_stride(&frames, target, max).unwrap();
    assert_eq!(stride(0.0, 8), 1, "off");
    assert_eq!(stride(0.03, 8), 1); // 10/255 = 0.039 at stride 1
    assert_eq!(stride(0.07, 8), 2); // 0.078 at stride 2
    assert_eq!(stride(0.11, 8), 3); // 0.118 at stride 3
    assert_eq!(stride(0.9, 8), 8, "never reached: the largest allowed");
    assert_eq!(stride(0.9, 4), 4);
}
