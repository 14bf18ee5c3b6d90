//! End to end: a few training steps on tiny synthetic snippets; resume; NaN detection.

use std::sync::atomic::AtomicBool;

use cbwloss::{
    error::CbwError,
    train::{checkpoint, NoopObserver, Trainer},
};

use crate::common::*;

#[test]
fn twenty_steps_with_the_full_preset_lower_the_loss() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = tmp.path().join("world");
    tiny_world(&world, 6);
    let mut c = tiny_config(&world, 20);
    c.train.learning_rate = 5e-4;
    let run = tmp.path().join("run");
    let mut t = Trainer::<B>::new(c, &run, dev(), false).expect("trainer");
    let s = t
        .run(&AtomicBool::new(false), &NoopObserver)
        .expect("trains");
    assert_eq!(s.steps, 20);
    let first: f32 = s.losses[..4].iter().sum::<f32>() / 4.0;
    let last: f32 = s.losses[16..].iter().sum::<f32>() / 4.0;
    assert!(
        last < first * 0.95,
        "loss must fall: first {first}, last {last}, all {:?}",
        s.losses
    );
    assert!(run.join("config.toml").exists() && run.join("metrics.jsonl").exists());
    let ckpt = checkpoint::latest(&run)
        .expect("reads")
        .expect("a checkpoint");
    for f in ["model.mpk", "optimizer.mpk", "state.json", "config.toml"] {
        assert!(ckpt.join(f).exists(), "checkpoint holds {f}");
    }
    // Validation ran at each epoch end (2 snippets -> 1 step per epoch), with depth metrics.
    assert!(!s.validation.is_empty() && s.validation[0].depth.is_some());
}

#[test]
fn a_fine_tuning_run_starts_from_the_other_runs_weights_and_refuses_other_networks() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = tmp.path().join("world");
    tiny_world(&world, 6);
    let run_a = tmp.path().join("a");
    Trainer::<B>::new(tiny_config(&world, 1), &run_a, dev(), false)
        .expect("trainer")
        .run(&AtomicBool::new(false), &NoopObserver)
        .expect("trains");
    let (_, trained) = checkpoint::load_run::<B>(&run_a, &dev()).expect("loads");
    let mut c = tiny_config(&world, 1);
    c.train.seed = 9;
    let fresh =
        Trainer::<B>::new(c.clone(), &tmp.path().join("fresh"), dev(), false).expect("trainer");
    c.model.init_from = Some(run_a.clone());
    let tuned =
        Trainer::<B>::new(c.clone(), &tmp.path().join("tuned"), dev(), false).expect("trainer");
    let values = |m: Option<&cbwloss::train::CbwModel<B>>| float_values(m.expect("a model"));
    assert_eq!(values(tuned.model()), float_values(&trained));
    assert_ne!(values(fresh.model()), float_values(&trained));
    assert_eq!(tuned.state().step, 0, "the step count starts afresh");
    // Other networks are refused, naming the run and the key; nothing is left behind.
    let bad = tmp.path().join("bad");
    let refusal = |c: cbwloss::config::Config, key: &str| {
        let e = Trainer::<B>::new(c, &bad, dev(), false)
            .err()
            .expect("refused")
            .to_string();
        assert!(e.contains("model.init_from") && e.contains(key), "{e}");
        assert!(!bad.exists());
        e
    };
    let mut other = c.clone();
    other.model.pose_net = cbwloss::models::pose_net::PoseNetKind::Pn7Gn;
    let e = refusal(other, "model.pose_net");
    assert!(e.contains(&run_a.display().to_string()), "{e}");
    // A run that is not there is refused, naming it.
    let mut missing = c.clone();
    missing.model.init_from = Some(tmp.path().join("no-such-run"));
    refusal(missing, "no-such-run");
    // ImageNet weights and a run's checkpoint both set DepthNet's encoder: one of them.
    c.model.encoder_weights = Some(tmp.path().join("encoder.pth"));
    refusal(c, "model.encoder_weights");
}

#[test]
fn a_diverging_run_stops_with_the_step_and_term_and_keeps_the_last_checkpoint() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = tmp.path().join("world");
    tiny_world(&world, 6);
    let mut c = tiny_config(&world, 6);
    c.train.learning_rate = 1e30;
    c.train.checkpoint_every = 1;
    let run = tmp.path().join("run");
    let err = Trainer::<B>::new(c, &run, dev(), false)
        .expect("trainer")
        .run(&AtomicBool::new(false), &NoopObserver)
        .expect_err("must diverge");
    let CbwError::NonFiniteLoss { step, term, .. } = &err else {
        panic!("unexpected error {err}")
    };
    assert!(*step >= 1, "the first step is finite");
    assert!(!term.is_empty());
    assert!(err.to_string().contains(&format!("step {step}")));
    let last = checkpoint::latest(&run)
        .expect("reads")
        .expect("a checkpoint before the NaN");
    assert!(
        last.ends_with(format!("step-{step:08}")),
        "{} vs step {step}",
        last.display()
    );
}

#[test]
fn five_frame_snippets_predicted_inverse_and_other_pose_nets_train() {
    use cbwloss::{config::InversePose, models::PoseNetKind};
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = tmp.path().join("world");
    tiny_world(&world, 6);
    for (i, (len, pose_net, inverse)) in [
        (5, PoseNetKind::Pn7Gn, InversePose::Predicted),
        (3, PoseNetKind::Resnet18, InversePose::Computed),
    ]
    .into_iter()
    .enumerate()
    {
        let mut c = tiny_config(&world, 2);
        c.data.snippet_length = len;
        c.model.pose_net = pose_net;
        c.model.inverse_pose = inverse;
        let run = tmp.path().join(format!("run{i}"));
        let s = Trainer::<B>::new(c, &run, dev(), false)
            .expect("trainer")
            .run(&AtomicBool::new(false), &NoopObserver)
            .expect("trains");
        assert_eq!(s.steps, 2, "{pose_net:?}");
        assert!(s.losses.iter().all(|l| l.is_finite()), "{:?}", s.losses);
        let terms = s.last.expect("values").terms.len();
        assert_eq!(terms, 10, "the full preset computes every term");
    }
}

#[test]
fn the_auto_mask_applies_from_its_step_on_and_stops_at_its_last_or_is_lifted_from_the_far_pixels() {
    // Training is deterministic: before `automask.from` the losses are those of a run without
    // the auto-mask, from that step on they are not; and a run whose auto-mask stops at
    // `automask.until` matches one whose mask goes on up to that step, not after it.
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = tmp.path().join("world");
    tiny_world(&world, 6);
    let released = |automask: bool, from: usize, until: Option<usize>, q: f64, name: &str| {
        let mut c = tiny_config(&world, 4);
        c.loss.automask = automask.then_some(cbwloss::config::Automask {
            dsc: true,
            from,
            until,
            release_quantile: q,
            ..Default::default()
        });
        Trainer::<B>::new(c, &tmp.path().join(name), dev(), false)
            .expect("trainer")
            .run(&AtomicBool::new(false), &NoopObserver)
            .expect("trains")
            .losses
    };
    let losses = |automask: bool, from: usize, until: Option<usize>, name: &str| {
        released(automask, from, until, 0.0, name)
    };
    let plain = losses(false, 0, None, "plain");
    let warm = losses(true, 2, None, "warm");
    assert_eq!(
        plain[..2],
        warm[..2],
        "warm-up steps run without the auto-mask"
    );
    assert_ne!(plain[2], warm[2], "the auto-mask applies from step 2");
    let stops = losses(true, 2, Some(3), "stops");
    assert_eq!(
        warm[..3],
        stops[..3],
        "the auto-mask is in force up to step 3"
    );
    assert_ne!(warm[3], stops[3], "and not from step 3 on");
    // With a release quantile the mask is lifted at step 3 from the far pixels only: the
    // same losses up to step 3, then neither the masked nor the unmasked ones.
    let far = released(true, 2, Some(3), 0.5, "far");
    assert_eq!(
        warm[..3],
        far[..3],
        "the whole auto-mask is in force up to step 3"
    );
    assert_ne!(far[3], warm[3], "from step 3 the far pixels are not masked");
    assert_ne!(far[3], stops[3], "and the rest still is");
}

#[test]
fn resuming_drops_log_records_after_the_checkpoint() {
    use cbwloss::train::metrics_log::{LogRecord, MetricsLog, METRICS_FILE};
    let dir = tempfile::tempdir().unwrap();
    let mut log = MetricsLog::open(dir.path()).unwrap();
    for step in 0..6 {
        log.write(&LogRecord::Train {
            step,
            epoch: 0,
            total: 1.0,
            terms: Default::default(),
            data_ms: 0.0,
            step_ms: 1.0,
            depth_mean: None,
            translation_mean: None,
            grad_norm: None,
            grad_clip_factor: None,
        })
        .unwrap();
        if step == 2 || step == 4 {
            log.write(&LogRecord::Validation {
                step: step + 1,
                epoch: 0,
                loss: 1.0,
                depth: None,
            })
            .unwrap();
        }
    }
    drop(log);
    let path = dir.path().join(METRICS_FILE);
    let mut text = std::fs::read_to_string(&path).unwrap();
    text.push_str("{\"kind\":\"train\",\"st"); // a line cut by a crash
    std::fs::write(&path, text).unwrap();
    drop(MetricsLog::open_at(dir.path(), 3).unwrap());
    let kept = MetricsLog::read(&path).unwrap();
    let steps: Vec<(bool, usize)> = kept
        .iter()
        .map(|r| match r {
            LogRecord::Train { step, .. } => (true, *step),
            LogRecord::Validation { step, .. }
            | LogRecord::Test { step, .. }
            | LogRecord::Lidar { step, .. } => (false, *step),
        })
        .collect();
    assert_eq!(steps, vec![(true, 0), (true, 1), (true, 2), (false, 3)]);
}

/// The learning curve merges the log's validation and test records and the final scores by
/// step, in step order; a validation without depth metrics adds no point.
#[test]
fn learning_curve_merges_records_by_step() {
    use cbwloss::demo::learning_curve;
    use cbwloss::eval::split::{AteScores, DepthScores};
    use cbwloss::eval::DepthMetrics;
    use cbwloss::train::metrics_log::LogRecord;
    let m = |abs_rel: f64| DepthMetrics {
        abs_rel,
        sq_rel: 0.0,
        rmse: 1.0,
        rmse_log: 0.0,
        a1: 0.5,
        a2: 0.0,
        a3: 0.0,
    };
    let scores = |abs_rel: f64| DepthScores {
        all: Some(m(abs_rel)),
        moving: None,
        moving_image_scaled: Some(m(2.0 * abs_rel)),
        scale_ratio: None,
        images: 1,
    };
    let ate = |mean: f64| AteScores {
        mean,
        std: 0.0,
        snippets: 1,
    };
    let records = vec![
        LogRecord::Test {
            step: 100,
            depth: scores(0.3),
            ate: ate(0.03),
        },
        LogRecord::Validation {
            step: 152,
            epoch: 0,
            loss: 0.5,
            depth: Some(m(0.35)),
        },
        LogRecord::Validation {
            step: 200,
            epoch: 1,
            loss: 0.5,
            depth: None,
        },
        LogRecord::Test {
            step: 200,
            depth: scores(0.25),
            ate: ate(0.02),
        },
    ];
    let (last_depth, last_ate) = (scores(0.2), ate(0.01));
    let curve = learning_curve(&records, Some((304, &last_depth, &last_ate)));
    let steps: Vec<usize> = curve.iter().map(|p| p.step).collect();
    assert_eq!(steps, [100, 152, 200, 304]);
    assert_eq!(curve[0].test.map(|t| t.abs_rel), Some(0.3));
    assert_eq!(curve[0].val, None);
    assert_eq!(curve[1].val.map(|v| v.abs_rel), Some(0.35));
    assert_eq!(curve[1].test, None);
    assert_eq!(curve[2].ate, Some(0.02));
    assert_eq!(curve[2].val, None);
    assert_eq!(
        curve[3].test_moving_image_scaled.map(|t| t.abs_rel),
        Some(0.4)
    );
    assert_eq!(curve[3].ate, Some(0.01));
}

/// Saving the step whose checkpoint `latest` names again (a stop request landing during that
/// step's save) keeps the existing folder untouched: it is never deleted and rewritten.
#[test]
fn saving_the_latest_step_again_keeps_its_checkpoint() {
    use cbwloss::train::{checkpoint::TrainState, trainer::optimizer, CbwModel};
    let tmp = tempfile::tempdir().expect("tempdir");
    let run = tmp.path().join("run");
    let world = tmp.path().join("world");
    tiny_world(&world, 6);
    let c = tiny_config(&world, 2);
    let optim = optimizer::<B>(&c);
    let state = TrainState {
        step: 2,
        epoch: 2,
        batch_in_epoch: 0,
        ..Default::default()
    };
    let a = CbwModel::<B>::init_seeded(&c, &dev(), 1);
    let dir = checkpoint::save(&run, &a, &optim, state, "", 2).expect("saves");
    let manifest = checkpoint::read_manifest(&dir).expect("reads");
    let b = CbwModel::<B>::init_seeded(&c, &dev(), 2);
    let again = checkpoint::save(&run, &b, &optim, state, "", 2).expect("saves again");
    assert_eq!(again, dir);
    assert_eq!(checkpoint::read_manifest(&dir).expect("reads"), manifest);
    assert_eq!(checkpoint::latest(&run).expect("reads"), Some(dir));
}

/// A failed image write says so (not "cannot read image") and leaves nothing behind.
#[test]
fn a_failed_image_write_says_write() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let path = tmp.path().join("out.png");
    let err = cbwloss::data::image_io::write_rgb8(&path, 4, 4, &[0u8; 5]).expect_err("short");
    assert!(err.to_string().contains("cannot write image"), "{err}");
    assert!(!path.exists());
}

/// A run writes TensorBoard events as it goes: the file-version header, every loss term and
/// the learning rate per step, validation metrics and pictures; every record's CRCs check.
#[test]
fn a_run_writes_tensorboard_events() {
    use cbwloss::train::tensorboard::{read_events, ValueKind, TB_DIR};
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = tmp.path().join("world");
    tiny_world(&world, 6);
    let c = tiny_config(&world, 2);
    let run = tmp.path().join("run");
    Trainer::<B>::new(c, &run, dev(), false)
        .expect("trainer")
        .run(&AtomicBool::new(false), &NoopObserver)
        .expect("trains");
    let files: Vec<_> = std::fs::read_dir(run.join(TB_DIR))
        .expect("tb/")
        .flatten()
        .map(|e| e.path())
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    assert!(files[0]
        .file_name()
        .is_some_and(|n| n.to_string_lossy().starts_with("events.out.tfevents.")));
    let events = read_events(&files[0]).expect("reads back");
    assert_eq!(events[0].file_version.as_deref(), Some("brain.Event:2"));
    let tagged = |tag: &str| -> Vec<(i64, ValueKind)> {
        events
            .iter()
            .flat_map(|e| {
                e.values
                    .iter()
                    .filter(|v| v.tag == tag)
                    .map(move |v| (e.step, v.kind.clone()))
            })
            .collect()
    };
    let total = tagged("loss/total");
    assert_eq!(total.iter().map(|t| t.0).collect::<Vec<_>>(), [0, 1]);
    assert!(matches!(total[0].1, ValueKind::Scalar(v) if v.is_finite() && v > 0.0));
    for tag in [
        "loss/photo_tgt",
        "loss/feat_ref",
        "train/learning_rate",
        "train/steps_per_second",
        "val/loss",
        "val/abs_rel",
    ] {
        assert!(!tagged(tag).is_empty(), "{tag}");
    }
    for tag in [
        "val/depth",
        "val/occlusion_ref_to_tgt",
        "val/occlusion_tgt_to_ref",
    ] {
        let images = tagged(tag);
        assert!(!images.is_empty(), "{tag}");
        let ValueKind::Image { height, width, png } = &images[0].1 else {
            panic!("{tag} is not an image")
        };
        let decoded = image::load_from_memory(png).expect("a PNG");
        assert_eq!(
            (decoded.height(), decoded.width()),
            (*height, *width),
            "{tag}"
        );
    }
    // A changed byte is caught by the record's CRC.
    let mut bytes = std::fs::read(&files[0]).expect("reads");
    let n = bytes.len();
    bytes[n - 10] ^= 0xff;
    std::fs::write(&files[0], bytes).expect("writes");
    assert!(read_events(&files[0]).is_err());
}

#[test]
fn batch_norm_recalibration_averages_the_batch_statistics_of_the_current_weights() {
    use burn::module::{Module, RunningState};
    use cbwloss::train::CbwModel;
    use cbwloss::{bench::synthetic_batch, config::Config, train::recalibrate_batch_norm};
    let mut config = Config::default();
    config.data.height = 64;
    config.data.width = 128;
    config.model.pose_net = "resnet18".parse().expect("pose net");
    let config = config.resolve().expect("valid config");
    let device = dev();
    let inverse = config.model.inverse_pose;
    let batch = |seed| synthetic_batch(&config, seed).to_device::<B>(&device);
    let (a, b) = (batch(3), batch(4));
    // Every running statistic of both networks, in module order.
    let stats = |m: &CbwModel<B>| -> Vec<Vec<f64>> {
        let mut m = m.clone();
        m.batch_norms_mut()
            .into_iter()
            .flat_map(|bn| {
                [
                    to_vec(bn.running_mean.value_sync()),
                    to_vec(bn.running_var.value_sync()),
                ]
            })
            .collect()
    };
    let momenta = |m: &CbwModel<B>| -> Vec<f64> {
        m.clone()
            .batch_norms_mut()
            .iter()
            .map(|bn| bn.momentum)
            .collect()
    };
    let model = CbwModel::<B>::init_seeded(&config, &device, 7);
    // The same weights with the running statistics a training pass moved: a clone (which
    // shares the weights) given running statistics of its own. (A second `init_seeded` would
    // race with other tests drawing from the backend's process-wide RNG between its seeding
    // and its draws, and could get other weights.)
    let mut moved = model.clone();
    for bn in moved.batch_norms_mut() {
        bn.running_mean = RunningState::from_record(bn.running_mean.clone().into_record());
        bn.running_var = RunningState::from_record(bn.running_var.clone().into_record());
    }
    let _ = cbwloss::train::forward_loss(&moved, &batch(5), &config.loss.build(), inverse);
    let before = stats(&model);
    assert_ne!(
        before,
        stats(&moved),
        "the statistics moved by a training pass"
    );

    let ab = recalibrate_batch_norm(&model, &[a.clone(), b.clone()], inverse);
    let only_a = recalibrate_batch_norm(&model, std::slice::from_ref(&a), inverse);
    let only_b = recalibrate_batch_norm(&model, std::slice::from_ref(&b), inverse);
    let from_moved = recalibrate_batch_norm(&moved, &[a.clone(), b.clone()], inverse);
    assert_eq!(
        stats(&model),
        before,
        "the model itself keeps its statistics"
    );
    assert_eq!(momenta(&ab), momenta(&model), "the momentum is restored");
    let n = before.len();
    assert!(
        n >= 2 * 20 * 2,
        "DepthNet's and the RN18 pose net's BatchNorms: {n} statistics"
    );
    let (s_ab, s_a, s_b, s_moved) = (
        stats(&ab),
        stats(&only_a),
        stats(&only_b),
        stats(&from_moved),
    );
    for i in 0..n {
        assert_ne!(s_a[i], s_b[i], "two batches differ in statistic {i}");
        for j in 0..s_ab[i].len() {
            let mean = 0.5 * (s_a[i][j] + s_b[i][j]);
            let scale = 1.0 + mean.abs();
            assert!(
                (s_ab[i][j] - mean).abs() <= tol::BN_RECALIBRATION * scale,
                "statistic {i}[{j}]: over two batches {} against the mean of each {mean}",
                s_ab[i][j]
            );
            assert!(
                (s_moved[i][j] - s_ab[i][j]).abs() <= tol::BN_RECALIBRATION * scale,
                "statistic {i}[{j}] depends on the statistics training left"
            );
        }
    }
}

#[test]
fn a_seeded_model_has_its_weights_at_once_whatever_draws_from_the_rng_later() {
    use burn::tensor::{Distribution, Tensor};
    use cbwloss::train::CbwModel;
    let values = |m: &CbwModel<B>| float_values(m);
    let c = cbwloss::config::Config::default()
        .resolve()
        .expect("valid config");
    let first = CbwModel::<B>::init_seeded(&c, &dev(), 11);
    let copy = first.clone();
    // Something else draws from the backend's global RNG before either is read.
    let _ = Tensor::<B, 1>::random([1000], Distribution::Default, &dev());
    let second = CbwModel::<B>::init_seeded(&c, &dev(), 11);
    let (v1, v2) = (values(&first), values(&second));
    assert!(v1.len() > 100, "both networks' parameters: {}", v1.len());
    assert!(v1 == v2, "the same seed gives the same weights");
    assert!(values(&copy) == v1, "a clone shares the weights");
    let other = CbwModel::<B>::init_seeded(&c, &dev(), 12);
    assert!(values(&other) != v1, "another seed gives other weights");
}

#[test]
fn batch_norm_recalibration_changes_the_evaluations_not_the_training() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = tmp.path().join("world");
    tiny_world(&world, 6);
    let run = |keep: usize, name: &str| {
        let mut c = tiny_config(&world, 3);
        c.train.bn_recalibration = keep;
        Trainer::<B>::new(c, &tmp.path().join(name), dev(), false)
            .expect("trainer")
            .run(&AtomicBool::new(false), &NoopObserver)
            .expect("trains")
    };
    let (plain, recal) = (run(0, "plain"), run(2, "recal"));
    assert_eq!(plain.losses, recal.losses, "the same training");
    assert_eq!(plain.validation.len(), recal.validation.len());
    let abs_rel = |s: &cbwloss::train::TrainSummary| -> Vec<f64> {
        s.validation
            .iter()
            .map(|v| v.depth.as_ref().expect("depth metrics").abs_rel)
            .collect()
    };
    let (a, b) = (abs_rel(&plain), abs_rel(&recal));
    assert!(
        a.iter().zip(&b).all(|(x, y)| x != y),
        "every validation sees other statistics: {a:?} against {b:?}"
    );
}

#[test]
fn the_weight_average_blends_each_update_in_with_its_decay() {
    use burn::module::{Module, Param};
    use burn::tensor::Tensor;
    use cbwloss::train::{CbwModel, WeightAverage};
    fn values<BK: burn::tensor::backend::Backend>(m: &CbwModel<BK>) -> Vec<Vec<f64>> {
        float_values(m)
    }
    let c = cbwloss::config::Config::default()
        .resolve()
        .expect("valid config");
    let a = CbwModel::<B>::init_seeded(&c, &dev(), 1);
    // The same parameters (ids) holding other values: 0.5 - a.
    struct Other;
    impl burn::module::ModuleMapper<B> for Other {
        fn map_float<const D: usize>(&mut self, param: Param<Tensor<B, D>>) -> Param<Tensor<B, D>> {
            let (id, t, mapper) = param.consume();
            Param::from_mapped_value(id, t.neg().add_scalar(0.5), mapper)
        }
    }
    let b = a.clone().map(&mut Other);
    let mut avg = WeightAverage::start(&a, 0.99);
    assert_eq!(avg.decay_at(0), 0.1, "(1 + t) / (10 + t) early on");
    assert_eq!(avg.decay_at(10_000), 0.99, "the decay later");
    avg.update(&b, 0);
    avg.update(&b, 1);
    // After two updates with b: d0·d1·a + (1 - d0·d1)·b, d0 = 1/10, d1 = 2/11.
    let w = 0.1 * 2.0 / 11.0;
    let (va, vb, got) = (values(&a), values(&b), values(avg.model()));
    assert_eq!(got.len(), va.len());
    let mut differing = 0;
    for ((x, y), g) in va.iter().zip(&vb).zip(&got) {
        for ((x, y), g) in x.iter().zip(y).zip(g) {
            let want = w * x + (1.0 - w) * y;
            assert!(
                (g - want).abs() <= tol::POSE_F32 * (1.0 + want.abs()),
                "{g} against {want}"
            );
            differing += usize::from(x != y);
        }
    }
    assert!(
        differing > 1000,
        "the two models differ ({differing} values)"
    );
    assert_eq!(values(&a), va, "the trained model is not touched");
}

#[test]
fn the_weight_average_changes_the_evaluations_not_the_training_and_resumes() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = tmp.path().join("world");
    tiny_world(&world, 6);
    let config = |steps: usize, decay: f64| {
        let mut c = tiny_config(&world, steps);
        c.train.weight_average = decay;
        c.train.checkpoint_every = 2;
        c
    };
    let run = |c, name: &str, resume: bool| train_in(tmp.path(), c, name, resume);
    let abs_rel = |s: &cbwloss::train::TrainSummary| -> Vec<f64> {
        s.validation
            .iter()
            .map(|v| v.depth.as_ref().expect("depth metrics").abs_rel)
            .collect()
    };
    let plain = run(config(4, 0.0), "plain", false);
    let averaged = run(config(4, 0.9), "avg", false);
    assert_eq!(plain.losses, averaged.losses, "the same training");
    let (a, b) = (abs_rel(&plain), abs_rel(&averaged));
    assert!(
        a.iter().zip(&b).all(|(x, y)| x != y),
        "every validation scores the average: {a:?} against {b:?}"
    );
    let ckpt = checkpoint::latest(&tmp.path().join("avg"))
        .expect("reads")
        .expect("a checkpoint");
    assert!(
        ckpt.join("average.mpk").exists(),
        "the checkpoint holds the average"
    );
    // Stopped after 2 steps and resumed: the same average, so the same last validation.
    let _ = run(config(2, 0.9), "halves", false);
    let resumed = run(config(4, 0.9), "halves", true);
    assert_eq!(
        resumed.losses,
        averaged.losses[2..],
        "the same training after the resume"
    );
    assert_eq!(
        abs_rel(&resumed).last(),
        b.last(),
        "the resumed run scores the same average"
    );
}

/// The relative bar: K times the previous running average, which then takes the clipped norm
/// (so a spike does not raise the bar); with a fixed bar too, the lower one holds.
#[test]
fn the_relative_clip_caps_a_spike_at_k_times_the_running_norm() {
    use cbwloss::train::clip::{GlobalClip, RUNNING_NORM_DECAY as D};
    let k2 = GlobalClip {
        max_norm: None,
        relative: Some(2.0),
    };
    let first = k2.apply(10.0, None);
    assert_eq!(
        (first.factor, first.running),
        (1.0, 10.0),
        "nothing to compare with"
    );
    let spike = k2.apply(10.0, Some(1.0));
    assert!((spike.factor - 0.2).abs() < 1e-12, "{spike:?}");
    assert!(
        (spike.running - (D + (1.0 - D) * 2.0)).abs() < 1e-12,
        "{spike:?}"
    );
    let usual = k2.apply(1.5, Some(1.0));
    assert_eq!(usual.factor, 1.0);
    assert!((usual.running - (D + (1.0 - D) * 1.5)).abs() < 1e-12);
    let both = GlobalClip {
        max_norm: Some(3.0),
        ..k2
    };
    assert_eq!(both.bar(Some(1.0)), Some(2.0));
    assert_eq!(both.bar(Some(4.0)), Some(3.0));
    assert_eq!(both.bar(None), Some(3.0));
    assert!(!GlobalClip::default().enabled() && GlobalClip::default().bar(Some(1.0)).is_none());
}

/// A run with the relative bar at K = 1 (clip whenever the norm exceeds the running average)
/// logs the norm of every step and a factor below 1 where it clipped, never at step 0; and a
/// resumed run continues with the saved running average, so its updates are the same.
#[test]
fn relative_clipping_logs_every_norm_and_resumes_with_its_running_average() {
    use cbwloss::train::metrics_log::LogRecord;
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = tmp.path().join("world");
    tiny_world(&world, 6);
    let config = |steps: usize| {
        let mut c = tiny_config(&world, steps);
        c.train.learning_rate = 5e-4;
        c.train.grad_clip_relative = Some(1.0);
        c.train.checkpoint_every = 2;
        c
    };
    let run = |c, name: &str, resume: bool| train_in(tmp.path(), c, name, resume);
    let records = |name: &str| -> Vec<(usize, Option<f32>, Option<f32>)> {
        std::fs::read_to_string(tmp.path().join(name).join("metrics.jsonl"))
            .expect("a metrics log")
            .lines()
            .filter_map(|l| match serde_json::from_str(l).expect("a record") {
                LogRecord::Train {
                    step,
                    grad_norm,
                    grad_clip_factor,
                    ..
                } => Some((step, grad_norm, grad_clip_factor)),
                _ => None,
            })
            .collect()
    };
    let whole = run(config(8), "whole", false);
    let logged = records("whole");
    assert_eq!(logged.len(), 8);
    assert!(logged.iter().all(|(_, n, _)| n.is_some_and(|v| v > 0.0)));
    assert_eq!(
        logged[0].2, None,
        "step 0 has no running average to clip to"
    );
    assert!(
        logged[2..]
            .iter()
            .any(|(_, _, f)| f.is_some_and(|v| v < 1.0)),
        "K = 1 clips some step after the checkpoint at 2: {logged:?}"
    );
    let _ = run(config(2), "halves", false);
    let resumed = run(config(8), "halves", true);
    assert_eq!(
        resumed.losses,
        whole.losses[2..],
        "the same updates after the resume"
    );
    assert_eq!(records("halves"), logged, "the same norms and clips");
}

/// Trains `config` in `dir/name` (resuming from its newest checkpoint when `resume`).
fn train_in(
    dir: &std::path::Path,
    config: cbwloss::config::Config,
    name: &str,
    resume: bool,
) -> cbwloss::train::TrainSummary {
    Trainer::<B>::new(config, &dir.join(name), dev(), resume)
        .expect("trainer")
        .run(&AtomicBool::new(false), &NoopObserver)
        .expect("trains")
}

/// Every float parameter of `module`, in visiting order.
fn parameter_values<M: burn::module::Module<B>>(module: &M) -> Vec<f64> {
    struct Collect(Vec<f64>);
    impl burn::module::ModuleVisitor<B> for Collect {
        fn visit_float<const D: usize>(
            &mut self,
            param: &burn::module::Param<burn::tensor::Tensor<B, D>>,
        ) {
            self.0.extend(to_vec(param.val()));
        }
    }
    let mut c = Collect(Vec::new());
    module.visit(&mut c);
    c.0
}

#[test]
fn camera_net_learns_at_its_own_rate_and_depth_net_at_the_base_rate() {
    // `train.pose_lr_factor` scales only CameraNet's step: after one step DepthNet's weights
    // are those of a run with one rate, CameraNet's are not; at factor 0 CameraNet stays as
    // it was initialised (AdamW's decoupled decay scales with the rate too). With
    // `train.pose_lr_from`, the steps before it are one-rate steps.
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = tmp.path().join("world");
    tiny_world(&world, 6);
    let trained = |factor: f64, from: usize, steps: usize, name: &str| {
        let mut c = tiny_config(&world, steps);
        c.train.pose_lr_factor = factor;
        c.train.pose_lr_from = from;
        let mut t = Trainer::<B>::new(c, &tmp.path().join(name), dev(), false).expect("trainer");
        let initial = t.model().expect("a model").clone();
        t.run(&AtomicBool::new(false), &NoopObserver)
            .expect("trains");
        (initial, t.model().expect("a model").clone())
    };
    let (_, one_rate) = trained(1.0, 0, 1, "one-rate");
    let (_, half) = trained(0.5, 0, 1, "half");
    assert_eq!(
        parameter_values(&one_rate.depth),
        parameter_values(&half.depth),
        "DepthNet's step does not depend on CameraNet's rate"
    );
    assert_ne!(
        parameter_values(&one_rate.camera),
        parameter_values(&half.camera),
        "CameraNet's step does"
    );
    let (initial, frozen) = trained(0.0, 0, 2, "frozen");
    assert_eq!(
        parameter_values(&initial.camera),
        parameter_values(&frozen.camera),
        "at factor 0 CameraNet does not move"
    );
    assert_ne!(
        parameter_values(&initial.depth),
        parameter_values(&frozen.depth),
        "while DepthNet trains"
    );
    // From step 1 on at factor 0: the first step is the one-rate step, and CameraNet stays
    // where it left it, while DepthNet keeps training.
    let (_, switched) = trained(0.0, 1, 2, "switched");
    assert_eq!(
        parameter_values(&one_rate.camera),
        parameter_values(&switched.camera),
        "CameraNet took the first step at the full rate, then stopped"
    );
    assert_ne!(
        parameter_values(&one_rate.depth),
        parameter_values(&switched.depth),
        "DepthNet took the second step too"
    );
}

#[test]
fn max_steps_is_the_runs_length_even_beyond_its_epochs() {
    // `--max-steps 3000` on a small training set trains 3000 steps, epoch after epoch, where
    // the paper's 150 epochs would have ended it earlier; without it, the epochs count.
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = tmp.path().join("world");
    tiny_world(&world, 6);
    let mut c = tiny_config(&world, 1);
    c.train.epochs = 2;
    let per_epoch = {
        let t =
            Trainer::<B>::new(c.clone(), &tmp.path().join("probe"), dev(), false).expect("trainer");
        t.steps_per_epoch()
    };
    c.train.max_steps = Some(per_epoch * 2 + 5);
    let t = Trainer::<B>::new(c.clone(), &tmp.path().join("long"), dev(), false).expect("trainer");
    assert_eq!(t.total_steps(), per_epoch * 2 + 5);
    c.train.max_steps = None;
    let t = Trainer::<B>::new(c, &tmp.path().join("epochs"), dev(), false).expect("trainer");
    assert_eq!(t.total_steps(), per_epoch * 2);
}

#[test]
fn a_resumed_run_extends_only_its_length_and_only_where_its_decay_stays_put() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = tmp.path().join("world");
    tiny_world(&world, 6);
    let run = tmp.path().join("run");
    let mut c = tiny_config(&world, 3);
    c.train.lr_decay_at = Some(0.5); // of 3 steps: the decayed rate from step 2
    Trainer::<B>::new(c.clone(), &run, dev(), false)
        .expect("trainer")
        .run(&AtomicBool::new(false), &NoopObserver)
        .expect("trains");
    let resume = |max_steps: usize, lr: f64| {
        let mut c = cbwloss::config::Config::from_run_dir(&run).expect("saved");
        c.train.max_steps = Some(max_steps);
        c.train.learning_rate = lr;
        Trainer::<B>::new(c, &run, dev(), true).map(|t| t.total_steps())
    };
    let lr = c.train.learning_rate;
    // Of 8 steps the decay would start at step 4: steps 2 and 3 ran at a rate it would not have.
    let e = resume(8, lr).expect_err("moves the decay").to_string();
    assert!(e.contains("lr_decay_at"), "{e}");
    let e = resume(4, lr * 2.0).expect_err("another key").to_string();
    assert!(e.contains("only its length"), "{e}");
    // Of 4 steps the decay starts at step 2, as it did.
    assert_eq!(resume(4, lr).expect("extends"), 4);
    assert_eq!(
        cbwloss::config::Config::from_run_dir(&run)
            .expect("saved")
            .train
            .max_steps,
        Some(4),
        "config.toml says the new length"
    );
}

/// The advice after DepthNet saturates names the real flag and offers the clip only to a run
/// without it (world 2's seed 2 saturated with the clip on: issue 42 Finding 7).
#[test]
fn the_saturation_advice_offers_the_clip_only_when_it_was_off() {
    let off = cbwloss::config::Config::default();
    let advice = cbwloss::train::saturation_advice(&off);
    assert!(advice.contains("--learning-rate") && advice.contains("grad_clip_relative=2"));
    let mut on = off.clone();
    on.train.grad_clip_relative = Some(2.0);
    let advice = cbwloss::train::saturation_advice(&on);
    assert!(
        advice.contains("already on") && !advice.contains("--set"),
        "{advice}"
    );
}

/// A run whose DepthNet saturates (forced here by a learning rate of 0.1) stops
/// `SATURATION_PATIENCE` steps later, with its last checkpoint at that step, instead of training
/// on towards nothing (issues 40 and 42: such runs trained on for hundreds of steps); with
/// `train.stop_on_saturation = false` the same run trains past that step.
#[test]
fn a_run_whose_depth_stays_saturated_stops_after_the_patience() {
    use cbwloss::train::SATURATION_PATIENCE;
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = tmp.path().join("world");
    tiny_world(&world, 6);
    let steps = 80;
    let mut c = tiny_config(&world, steps);
    // 0.1 saturates at step 1 or 2 (1.0 runs the validation loss to NaN first).
    c.train.learning_rate = 0.1;
    let run = tmp.path().join("stops");
    let s = Trainer::<B>::new(c.clone(), &run, dev(), false)
        .expect("trainer")
        .run(&AtomicBool::new(false), &NoopObserver)
        .expect("a saturated run ends without an error in the library");
    let first = s
        .depth_saturated_at
        .expect("a learning rate of 0.1 saturates the depth");
    let end = s
        .stopped_on_saturation
        .expect("the run stops on the lasting saturation");
    assert!(
        end >= first + SATURATION_PATIENCE && end < steps,
        "saturated at {first}, stopped at {end}"
    );
    assert_eq!(s.steps, end, "the summary counts the steps done");
    let ckpt = checkpoint::latest(&run)
        .expect("reads")
        .expect("a checkpoint");
    assert_eq!(
        ckpt.file_name().map(|n| n.to_string_lossy().into_owned()),
        Some(format!("step-{end:08}")),
        "the last checkpoint is at the stopping step"
    );

    c.train.stop_on_saturation = false;
    c.train.max_steps = Some(end + 2);
    let s = Trainer::<B>::new(c, &tmp.path().join("trains-on"), dev(), false)
        .expect("trainer")
        .run(&AtomicBool::new(false), &NoopObserver)
        .expect("trains");
    assert_eq!(s.depth_saturated_at, Some(first), "the same run saturates");
    assert_eq!(s.stopped_on_saturation, None);
    assert_eq!(s.steps, end + 2, "without the stop it trains to its end");
}
