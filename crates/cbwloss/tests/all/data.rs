//! The synthetic world and the sequence folders: determinism, layout, and the oracle check that
//! world, geometry and conventions agree.

use cbwloss::{
    data::{
        sequence::Sequence,
        synthetic::{
            kitti_like_intrinsics, Light, Material, Scene, SceneBox, SceneParams, WorldVersion,
            CAMERA_HEIGHT, MAX_ACCELERATION, MAX_DECELERATION, TURN_SHARE,
        },
        synthetic_dataset::{generate, SynthConfig},
        SnippetDataset,
    },
    geometry::{bilinear_sample, camera_flow_warp, pose_vec_to_mat, Intrinsics},
    losses::{occlusion::occlusion_mask, photometric::photometric_error},
};

use crate::common::*;

#[test]
fn the_world_is_deterministic_by_seed() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    tiny_world(&a, 4);
    tiny_world(&b, 4);
    for rel in [
        "train/seq_000/image/000003.png",
        "test/seq_000/depth/000001.png",
        "val/seq_000/poses.txt",
    ] {
        assert_eq!(
            std::fs::read(a.join(rel)).expect("a"),
            std::fs::read(b.join(rel)).expect("b"),
            "{rel}"
        );
    }
    // Reusing a world with the same settings is a no-op; other settings are refused.
    let cfg = tiny_world(&a, 4);
    let other = SynthConfig { seed: 6, ..cfg };
    assert!(generate(&a, &other, &|_, _| {}).is_err());
    // The splits hold different sequences.
    assert_ne!(
        std::fs::read(a.join("train/seq_000/image/000000.png")).expect("train"),
        std::fs::read(a.join("test/seq_000/image/000000.png")).expect("test")
    );
    let seq = Sequence::open(&a.join("train/seq_000")).expect("opens");
    assert_eq!(seq.frames.len(), 4);
    assert!(seq.poses.is_some() && seq.depth.is_some() && seq.moving.is_some());
    // Messages name a part of a folder by its first and last frames.
    let part = seq.select(&[1, 2]);
    assert!(
        part.label().ends_with("seq_000 (frames 000001..000002, 2)"),
        "{}",
        part.label()
    );
    let ds = SnippetDataset::new(vec![seq], 3, 64, 128).expect("snippets");
    assert_eq!(ds.len(), 2);
    let batch = ds.load(&[0, 1]).expect("loads");
    assert_eq!(batch.frames.len(), 3);
    assert_eq!(batch.frames[0].len(), 2 * 3 * 64 * 128);
    assert!(batch.gt_depth.is_some() && batch.gt_tgt_to_ref.is_some());
}

/// Warping the reference into the target with ground-truth depth and pose reproduces the target
/// on static, in-view pixels; the ground-truth occlusion check flags moving objects.
#[test]
fn oracle_warp_reproduces_the_target_on_static_pixels() {
    oracle_check(WorldVersion::Street);
}

/// The same oracle check on the driving world.
#[test]
fn oracle_warp_reproduces_the_target_on_static_pixels_of_the_driving_world() {
    oracle_check(WorldVersion::Driving);
}

fn oracle_check(world: WorldVersion) {
    let (h, w) = (96, 320);
    let k = kitti_like_intrinsics(h, w);
    let mut static_err = Vec::new();
    let mut wrong_err = Vec::new();
    let (mut occ_moving, mut n_moving, mut occ_static, mut n_static) =
        (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for seed in [11u64, 12, 13] {
        // The frame at which the crossing vehicle passes the camera's lane (in view ahead).
        let scene = Scene::generate(SceneParams {
            frames: 40,
            seed,
            world,
        });
        let crossing = scene
            .boxes
            .iter()
            .find(|b| b.velocity[0].abs() > 1e-9)
            .expect("every scene has a crossing vehicle");
        let x0 = 0.5 * (crossing.min[0] + crossing.max[0]);
        let f = (0..39)
            .min_by_key(|&f| {
                let x = x0 + crossing.velocity[0] * f as f64;
                ((x - scene.camera_to_world[f].t[0]).abs() * 1e3) as i64
            })
            .unwrap_or(0);
        let (tgt, refr) = (scene.render(f, &k, h, w), scene.render(f + 1, &k, h, w));
        let t_w_tgt = scene.camera_to_world[f];
        let t_w_ref = scene.camera_to_world[f + 1];
        let tgt_to_ref = t_w_ref.inverse().compose(&t_w_tgt);
        let ref_to_tgt = tgt_to_ref.inverse();
        // Sky has no depth: put it far away (it only rotates) and leave it out of the error.
        let depth = |d: &[f32]| -> Vec<f32> {
            d.iter()
                .map(|v| if *v > 0.0 { *v } else { 1000.0 })
                .collect()
        };
        let (kt, ki) = Intrinsics::batch_tensors::<B>(&[k], &dev());
        let pose = |s: &cbwloss::geometry::Se3| {
            pose_vec_to_mat(tensor(s.to_vec().map(|v| v as f32).to_vec(), [1, 6]))
        };
        let d_tgt = tensor(depth(&tgt.depth), [1, 1, h, w]);
        let d_ref = tensor(depth(&refr.depth), [1, 1, h, w]);
        let warp_b = camera_flow_warp(d_tgt.clone(), kt.clone(), ki.clone(), pose(&tgt_to_ref));
        let warp_f = camera_flow_warp(d_ref, kt.clone(), ki.clone(), pose(&ref_to_tgt));
        let i_tgt = tensor(tgt.planar_rgb(), [1, 3, h, w]);
        let i_ref = tensor(refr.planar_rgb(), [1, 3, h, w]);
        let synth = bilinear_sample(i_ref.clone(), warp_b.pixels.clone());
        let err = to_vec(photometric_error(i_tgt.clone(), synth));
        let valid = to_vec(warp_b.valid.clone());
        let occ = to_vec(occlusion_mask(
            warp_b.flow.clone(),
            bilinear_sample(warp_f.flow.clone(), warp_b.pixels.clone()),
        ));
        // A wrong pose (the inverse) as the control.
        let wrong = camera_flow_warp(d_tgt, kt, ki, pose(&ref_to_tgt));
        let err_wrong = to_vec(photometric_error(
            i_tgt,
            bilinear_sample(i_ref, wrong.pixels.clone()),
        ));
        let valid_wrong = to_vec(wrong.valid);
        for i in 0..h * w {
            let is_static = tgt.moving[i] == 0 && tgt.depth[i] > 0.0;
            let (x, y) = (i % w, i / w);
            let interior = x > 2 && x < w - 3 && y > 2 && y < h - 3;
            if valid[i] == 1.0 {
                if tgt.moving[i] > 0 {
                    occ_moving += occ[i];
                    n_moving += 1.0;
                } else if is_static {
                    occ_static += occ[i];
                    n_static += 1.0;
                }
            }
            if is_static && interior && valid[i] == 1.0 && occ[i] == 0.0 {
                static_err.push(err[i]);
            }
            if is_static && interior && valid_wrong[i] == 1.0 {
                wrong_err.push(err_wrong[i]);
            }
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (ok, bad) = (mean(&static_err), mean(&wrong_err));
    assert!(
        static_err.len() > 10_000,
        "enough static pixels: {}",
        static_err.len()
    );
    let mut sorted = static_err.clone();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let median = sorted[sorted.len() / 2];
    eprintln!(
        "oracle: median {median:.4}, mean {ok:.4}, wrong-pose mean {bad:.4}, {} static pixels",
        static_err.len()
    );
    assert!(
        static_err.len() > 10_000,
        "enough static pixels: {}",
        static_err.len()
    );
    // Bilinear resampling of sharp texture edges leaves a tail (the mean); the typical static
    // pixel is reproduced almost exactly (identical images score (1-α)·ε = 0.0015).
    assert!(
        median < 0.02,
        "oracle median photometric error on static pixels {median} (mean {ok})"
    );
    assert!(
        bad > 3.0 * ok,
        "the wrong pose must be clearly worse: {bad} vs {ok}"
    );
    let (rate_moving, rate_static) = (
        occ_moving / n_moving.max(1.0),
        occ_static / n_static.max(1.0),
    );
    assert!(
        n_moving > 100.0,
        "the scenes show moving objects: {n_moving} pixels"
    );
    eprintln!("{world:?}: occlusion flags moving pixels {rate_moving:.4}, static {rate_static:.4}");
    // A property of world 1's traffic at these frames, not of the geometry: in world 2 the
    // camera may crawl or stand at the crossing frame (seeds 11-13: 0.012 against 0.006).
    if world == WorldVersion::Street {
        assert!(
            rate_moving > 5.0 * rate_static,
            "occlusion flags moving pixels {rate_moving} vs static {rate_static}"
        );
    }
}

/// No vehicle drives into the camera: over many sequences, nothing is ever nearer than 1 m
/// (parked and oncoming vehicles pass at 2 m or more; a crossing vehicle that met the camera
/// used to fill whole frames with a wall at 1 m).
#[test]
fn nothing_ever_drives_into_the_camera() {
    let (h, w) = (32, 96);
    let k = kitti_like_intrinsics(h, w);
    for (world, seed) in (0..30u64)
        .map(|s| (WorldVersion::Street, s))
        .chain((0..30u64).map(|s| (WorldVersion::Driving, s)))
    {
        let scene = Scene::generate(SceneParams {
            frames: 40,
            seed,
            world,
        });
        for f in 0..40 {
            let frame = scene.render(f, &k, h, w);
            let nearest = frame
                .depth
                .iter()
                .filter(|d| **d > 0.0)
                .fold(f32::INFINITY, |a, b| a.min(*b));
            assert!(
                nearest > 1.0,
                "{world:?} seed {seed} frame {f}: something at {nearest} m"
            );
        }
    }
}

/// World 2's ego-motion is a driver's: within a car's acceleration and braking, stopping
/// (the camera then stands still, pose for pose), and with a speed that varies far more than
/// world 1's, so that "every step is the mean step" no longer nearly holds.
#[test]
fn the_driving_world_stops_and_goes_within_a_cars_limits() {
    let speeds = |world, seed| -> Vec<f64> {
        let scene = Scene::generate(SceneParams {
            frames: 120,
            seed,
            world,
        });
        scene
            .camera_to_world
            .windows(2)
            .map(|p| {
                let d = [0, 1, 2].map(|i| p[1].t[i] - p[0].t[i]);
                (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
            })
            .collect()
    };
    let spread = |v: &[f64]| {
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64;
        var.sqrt() / mean.max(1e-9)
    };
    let (mut stops, mut street_spread, mut driving_spread) = (0, 0.0, 0.0);
    for seed in 0..12u64 {
        let v = speeds(WorldVersion::Driving, seed);
        // Speeds from positions: the sideways swing in the lane makes the path up to 0.2 %
        // longer than the distance the speed drives.
        for pair in v.windows(2) {
            let dv = pair[1] - pair[0];
            assert!(
                (-MAX_DECELERATION - 2e-3..=MAX_ACCELERATION + 2e-3).contains(&dv),
                "seed {seed}: {dv} m/frame²"
            );
        }
        assert!(
            v.iter().all(|s| *s <= 1.4 * 1.25 * 1.12 + 1e-9),
            "seed {seed}: too fast"
        );
        if v.contains(&0.0) {
            stops += 1;
        }
        driving_spread += spread(&v) / 12.0;
        street_spread += spread(&speeds(WorldVersion::Street, seed)) / 12.0;
    }
    assert!(stops >= 3, "{stops} of 12 sequences stop");
    assert!(
        driving_spread > 2.0 * street_spread,
        "speed spread {driving_spread} against world 1's {street_spread}"
    );
    // Standing still: the same pose, rotation included (no shake, no turning on the spot),
    // from the second frame of a stop on (the first still has the shake of the braking car).
    let scene = (0..12u64)
        .map(|seed| {
            Scene::generate(SceneParams {
                frames: 120,
                seed,
                world: WorldVersion::Driving,
            })
        })
        .find(|s| s.camera_to_world.windows(2).any(|p| p[0].t == p[1].t))
        .expect("a sequence that stops");
    for p in scene.camera_to_world.windows(3) {
        if p[0].t == p[1].t && p[1].t == p[2].t {
            assert_eq!(p[1].r, p[2].r, "a standing camera does not rotate");
        }
    }
    // Deterministic by seed, and world 2 is another world than world 1.
    assert_eq!(
        speeds(WorldVersion::Driving, 3),
        speeds(WorldVersion::Driving, 3)
    );
    assert_ne!(
        speeds(WorldVersion::Driving, 3),
        speeds(WorldVersion::Street, 3)
    );
}

/// World 2 turns into a cross street at a T-junction in about [`TURN_SHARE`] of its
/// sequences: a quarter circle at a driver's turning speed (at most 5° a frame), ending in the
/// cross street's right-hand lane, heading along it.
#[test]
fn the_driving_world_turns_at_junctions() {
    let (mut turns, mut completed) = (0, 0);
    for seed in 0..30u64 {
        let scene = Scene::generate(SceneParams {
            frames: 80,
            seed,
            world: WorldVersion::Driving,
        });
        let poses = &scene.camera_to_world;
        // The heading: where the camera's z axis points, in the ground plane.
        let yaw = |i: usize| poses[i].r[0][2].atan2(poses[i].r[2][2]);
        for i in 1..poses.len() {
            let step = (yaw(i) - yaw(i - 1)).abs().to_degrees();
            assert!(step < 5.0, "seed {seed} frame {i}: {step}° in one frame");
        }
        let last = poses.len() - 1;
        let Some(zc) = scene.cross_street else {
            assert!(
                yaw(last).abs() < 0.1,
                "seed {seed}: no cross street, yet it turned"
            );
            continue;
        };
        turns += 1;
        if yaw(last).abs() > 1.55 {
            completed += 1;
            // Out of the turn: in the lane on the right of the cross street's centre line.
            let dir = yaw(last).signum();
            let lane = zc - dir * 1.75;
            assert!(
                (poses[last].t[2] - lane).abs() < 0.05,
                "seed {seed}: at z {} after the turn, the lane is at {lane}",
                poses[last].t[2]
            );
        }
    }
    assert!(
        completed >= 3,
        "{completed} of {turns} turns end in the cross street"
    );
    let share = turns as f64 / 30.0;
    assert!(
        (TURN_SHARE - 0.2..=TURN_SHARE + 0.2).contains(&share),
        "{turns} of 30 sequences turn"
    );
    eprintln!("{turns} of 30 sequences turn, {completed} out of the turn by frame 80");
}

/// World 2's sun casts shadows: the road under a roof is lit by the sky alone. The same view
/// rendered with and without a roof 4 m over the road between 10 and 14 m ahead, the sun
/// straight overhead: under it the road is `ambient / (ambient + sun)` as bright, and the
/// road nearer than the roof's shadow is untouched.
#[test]
fn the_sun_casts_shadows() {
    let (h, w) = (96, 320);
    let k = kitti_like_intrinsics(h, w);
    let (ambient, sun) = (0.4, 0.6);
    let open = Scene {
        boxes: Vec::new(),
        camera_to_world: vec![cbwloss::geometry::Se3::identity()],
        road_seed: 3,
        cross_street: None,
        light: Some(Light {
            to_sun: [0.0, -1.0, 0.0],
            sun,
            ambient,
            tint: [1.0; 3],
        }),
    };
    let mut roofed = open.clone();
    roofed.boxes.push(SceneBox {
        min: [-30.0, CAMERA_HEIGHT - 4.2, 10.0],
        max: [30.0, CAMERA_HEIGHT - 4.0, 14.0],
        velocity: [0.0; 3],
        follows_camera: false,
        material: Material::Plain { color: [0.5; 3] },
    });
    let (a, b) = (open.render(0, &k, h, w), roofed.render(0, &k, h, w));
    let mean_ratio = |near: f64, far: f64| {
        let (mut lit, mut shaded) = (0.0, 0.0);
        for i in 0..h * w {
            let d = f64::from(a.depth[i]);
            if d > near && d < far && a.depth[i] == b.depth[i] {
                lit += (0..3).map(|c| f64::from(a.rgb[3 * i + c])).sum::<f64>();
                shaded += (0..3).map(|c| f64::from(b.rgb[3 * i + c])).sum::<f64>();
            }
        }
        assert!(lit > 0.0, "road pixels between {near} and {far} m");
        shaded / lit
    };
    let under = mean_ratio(10.5, 13.5);
    let expected = ambient / (ambient + sun);
    assert!(
        (under - expected).abs() < 0.02,
        "under the roof the road is {under} as bright, expected {expected}"
    );
    let before = mean_ratio(5.0, 9.5);
    assert!((before - 1.0).abs() < 1e-9, "before the shadow: {before}");
}

/// World 1 is the world of the published numbers: its poses are those the generator gave
/// before world 2 existed, and `dataset.json` files without `world_version` read as world 1.
/// Provenance of the golden values: printed by the generator once world 2 was added, after a
/// world 1 it wrote (`cbw synth --sequences 8 --frames 40 --size 64x160 --seed 0`) was found
/// byte for byte the same, file by file, as the one the binary of commit 088b48b (before
/// `WorldVersion`) wrote with the same settings.
#[test]
fn world_one_is_the_published_world() {
    let scene = Scene::generate(SceneParams {
        frames: 40,
        seed: 7,
        world: WorldVersion::Street,
    });
    let t = scene.camera_to_world[39].t;
    let golden = WORLD_ONE_SEED7_FRAME39;
    for i in 0..3 {
        assert!((t[i] - golden[i]).abs() < 1e-12, "{t:?} against {golden:?}");
    }
    assert_eq!(scene.boxes.len(), WORLD_ONE_SEED7_BOXES);
    let old: SynthConfig = serde_json::from_str(
        r#"{"train_sequences":1,"val_sequences":1,"test_sequences":1,"frames":4,"height":64,"width":128,"seed":5}"#,
    )
    .expect("an older dataset.json's config reads");
    assert_eq!(old.world_version, 1);
}

/// [`world_one_is_the_published_world`]'s golden values.
const WORLD_ONE_SEED7_FRAME39: [f64; 3] = [1.1356333598287869, 0.0, 22.628141552069252];
/// See [`WORLD_ONE_SEED7_FRAME39`].
const WORLD_ONE_SEED7_BOXES: usize = 24;
