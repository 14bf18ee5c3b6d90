//! Configuration: defaults once, TOML overrides, unknown keys rejected by name.

use cbwloss::{
    config::{Automask, Config, DscEpsilon, LossConfig},
    losses::{AutomaskPhase, LossWeights, Preset},
};

#[test]
fn defaults_follow_the_paper() {
    let c = Config::default().resolve().expect("defaults are valid");
    assert_eq!(c.loss.preset, Preset::Full);
    assert_eq!(c.loss.weights, Some(Preset::Full.weights()));
    assert_eq!(c.train.learning_rate, 1e-4);
    assert_eq!(c.train.batch_size, 2);
    assert_eq!(c.train.epochs, 150);
    // PyTorch's AdamW defaults, not burn's.
    assert_eq!(c.train.adam_epsilon, 1e-8);
    assert_eq!(c.train.weight_decay, 1e-2);
}

#[test]
fn toml_overrides_and_round_trips() {
    let c = Config::from_toml_str(
        "[loss]\npreset = \"baseline\"\n[data]\nheight = 64\nsnippet_length = 5\n",
    )
    .expect("parses");
    assert_eq!(c.loss.preset, Preset::Baseline);
    assert_eq!(c.data.height, 64);
    assert_eq!(c.data.width, 416, "unset keys keep their defaults");
    let resolved = c.resolve().expect("valid");
    let again = Config::from_toml_str(&resolved.to_toml()).expect("resolved config parses back");
    assert_eq!(again, resolved);
}

#[test]
fn unknown_keys_are_errors_that_name_the_key() {
    let e = Config::from_toml_str("[train]\nlearning_rat = 0.1\n").expect_err("typo must fail");
    assert!(e.contains("learning_rat"), "{e}");
    let e = Config::from_toml_str("[trian]\n").expect_err("unknown section");
    assert!(e.contains("trian"), "{e}");
}

#[test]
fn bad_values_are_rejected() {
    let mut c = Config::default();
    c.data.height = 100;
    assert!(c.clone().resolve().is_err());
    c.data.height = 128;
    c.data.snippet_length = 4;
    assert!(c.clone().resolve().is_err());
    c.data.snippet_length = 3;
    for gauge in [-0.1, f64::NAN] {
        c.loss.scale_gauge = gauge;
        let e = c.clone().resolve().expect_err("bad gauge").to_string();
        assert!(e.contains("loss.scale_gauge"), "{e}");
    }
    c.loss.scale_gauge = 0.0;
    for fraction in [-0.1, 0.5, f64::NAN] {
        c.loss.photo_outlier_fraction = fraction;
        let e = c.clone().resolve().expect_err("bad fraction").to_string();
        assert!(e.contains("loss.photo_outlier_fraction"), "{e}");
    }
    c.loss.photo_outlier_fraction = 0.0;
    // Weights that leave nothing to train (all fourteen 0 made burn's autodiff panic:
    // "Node should have a step registered"); smoothness alone trains no pose.
    let only_smoothness = LossWeights {
        smooth_depth_tgt: 0.01,
        ..LossWeights::from_row([0.0; 14])
    };
    for weights in [LossWeights::from_row([0.0; 14]), only_smoothness] {
        let mut c = c.clone();
        c.loss.weights = Some(weights);
        let e = c.resolve().expect_err("nothing warps").to_string();
        assert!(e.contains("loss.weights") && e.contains("photo_tgt"), "{e}");
    }
    // The auto-mask's settings live in its table, so none can be set without it.
    let with_mask = |a: Automask| {
        let mut c = c.clone();
        c.loss.automask = Some(a);
        c.resolve().map_err(|e| e.to_string())
    };
    let e = with_mask(Automask {
        from: 100,
        until: Some(100),
        ..Default::default()
    })
    .expect_err("until not after from");
    assert!(e.contains("not after loss.automask.from"), "{e}");
    assert!(with_mask(Automask {
        from: 100,
        until: Some(101),
        ..Default::default()
    })
    .is_ok());
    for flow in [-1.0, f64::NAN] {
        let e = with_mask(Automask {
            min_flow: flow,
            ..Default::default()
        })
        .expect_err("bad gate");
        assert!(e.contains("loss.automask.min_flow"), "{e}");
    }
    for margin in [-0.1, f64::INFINITY] {
        let e = with_mask(Automask {
            margin,
            ..Default::default()
        })
        .expect_err("bad margin");
        assert!(e.contains("loss.automask.margin"), "{e}");
    }
    for (q, until) in [
        (0.5, None),
        (1.0, Some(10)),
        (-0.5, Some(10)),
        (f64::NAN, Some(10)),
    ] {
        let e = with_mask(Automask {
            release_quantile: q,
            until,
            ..Default::default()
        })
        .expect_err("bad release quantile");
        assert!(e.contains("loss.automask.release_quantile"), "{q}: {e}");
    }
    assert!(with_mask(Automask {
        release_quantile: 0.5,
        until: Some(10),
        ..Default::default()
    })
    .is_ok());
    for k in [0.5, 0.0, f64::NAN, f64::INFINITY] {
        c.train.grad_clip_relative = Some(k);
        let e = c
            .clone()
            .resolve()
            .expect_err("bad relative bar")
            .to_string();
        assert!(e.contains("train.grad_clip_relative"), "{e}");
    }
    c.train.grad_clip_relative = Some(1.0);
    for n in [0.0, -1.0, f64::NAN] {
        c.train.grad_clip_global = Some(n);
        let e = c.clone().resolve().expect_err("bad global bar").to_string();
        assert!(e.contains("train.grad_clip_global"), "{e}");
    }
    c.train.grad_clip_global = Some(5.0);
    assert!(c.clone().resolve().is_ok());
    (c.train.grad_clip_global, c.train.grad_clip_relative) = (None, None);
    let mut w = Preset::Full.weights();
    w.photo_tgt = -1.0;
    c.loss.weights = Some(w);
    let e = c.resolve().expect_err("negative weight").to_string();
    assert!(e.contains("loss.weights.photo_tgt"), "{e}");
}

#[test]
fn learning_rate_schedule_warms_up_then_decays_once() {
    let mut c = Config::default();
    c.train.learning_rate = 1e-3;
    c.train.warmup_steps = 4;
    c.train.lr_decay_at = Some(0.75);
    let t = &c.train;
    let close = |a: f64, b: f64| (a - b).abs() < 1e-15;
    assert!(
        close(t.learning_rate_at(0, 100), 2.5e-4),
        "warm-up step 1 of 4"
    );
    assert!(
        close(t.learning_rate_at(3, 100), 1e-3),
        "end of the warm-up"
    );
    assert!(close(t.learning_rate_at(74, 100), 1e-3), "before the decay");
    assert!(
        close(t.learning_rate_at(75, 100), 1e-4),
        "decayed by the default 0.1"
    );
    assert!(close(t.learning_rate_at(99, 100), 1e-4));
    // The paper's constant rate when unset.
    assert!(close(
        Config::default().train.learning_rate_at(99, 100),
        1e-4
    ));
    for bad in [
        "lr_decay_at = 1.0",
        "lr_decay_at = 0.0",
        "lr_decay_factor = 0.0",
        "lr_decay_factor = 2.0",
    ] {
        let e = Config::from_toml_str(&format!("[train]\n{bad}\n"))
            .expect("parses")
            .resolve()
            .expect_err(bad);
        assert!(e.to_string().contains("lr_decay"), "{bad}: {e}");
    }
    for bad in [
        "pose_lr_factor = -0.1",
        "pose_lr_factor = 1.5",
        "pose_lr_factor = nan",
    ] {
        let e = Config::from_toml_str(&format!("[train]\n{bad}\n"))
            .expect("parses")
            .resolve()
            .expect_err(bad);
        assert!(e.to_string().contains("train.pose_lr_factor"), "{bad}: {e}");
    }
    assert_eq!(
        Config::default().train.pose_lr_factor,
        1.0,
        "one rate, as the paper"
    );
    // The switch step needs a rate to switch to.
    let e = Config::from_toml_str("[train]\npose_lr_from = 400\n")
        .expect("parses")
        .resolve()
        .expect_err("pose_lr_from without a factor");
    assert!(e.to_string().contains("train.pose_lr_from"), "{e}");
    let ok = Config::from_toml_str("[train]\npose_lr_from = 400\npose_lr_factor = 0.1\n")
        .expect("parses")
        .resolve()
        .expect("pose_lr_from with a factor");
    assert_eq!(ok.train.pose_lr_from, 400);
    assert_eq!(Config::default().train.pose_lr_from, 0, "from the start");
}

#[test]
fn the_auto_masks_phase_follows_the_step_from_from_to_until() {
    let mut loss = LossConfig {
        automask: Some(Automask {
            dsc: true,
            ..Default::default()
        }),
        ..Default::default()
    };
    let phases = |l: &LossConfig| [0, 49, 50, 79, 80, 1000].map(|s| l.phase_at(s));
    use AutomaskPhase::{Masked, Released, Unmasked};
    assert_eq!(phases(&loss), [Masked; 6], "from step 0 on, throughout");
    let a = loss.automask.as_mut().expect("on");
    a.from = 50;
    assert_eq!(
        phases(&loss),
        [Unmasked, Unmasked, Masked, Masked, Masked, Masked]
    );
    let a = loss.automask.as_mut().expect("on");
    a.until = Some(80);
    assert_eq!(
        phases(&loss),
        [Unmasked, Unmasked, Masked, Masked, Unmasked, Unmasked],
        "without a release quantile the whole mask is lifted at until"
    );
    let a = loss.automask.as_mut().expect("on");
    a.release_quantile = 0.6;
    assert_eq!(
        phases(&loss),
        [Unmasked, Unmasked, Masked, Masked, Released, Released]
    );
    // Every phase is the same loss (weights and the other options), only its phase differs.
    let full = loss.build();
    assert_eq!(full.phase, Masked);
    let warmup = full.in_phase(Unmasked);
    assert_eq!(warmup.options, full.options);
    assert_eq!(warmup.weights, full.weights);
    loss.automask = None;
    assert_eq!(phases(&loss), [Masked; 6], "without the auto-mask");
}

#[test]
fn old_flat_loss_keys_are_read_as_the_automask_table_and_the_epsilon_unit() {
    // A run directory's config.toml as earlier versions wrote it (abridged).
    let old = "[loss]\npreset = \"full\"\nautomask = true\nautomask_dsc = true\n\
               automask_from = 100\nautomask_release_quantile = 0.0\nautomask_min_flow = 0.0\n\
               automask_margin = 0.0\nrelative_dsc_epsilon = false\nlocal_dsc_epsilon = true\n";
    let c = Config::from_toml_str(old).expect("an old run's config reads");
    assert_eq!(
        c.loss.automask,
        Some(Automask {
            from: 100,
            dsc: true,
            ..Default::default()
        })
    );
    assert_eq!(c.loss.dsc_epsilon, DscEpsilon::LocalMean);
    let off = "[loss]\nautomask = false\nautomask_dsc = false\nautomask_from = 0\n\
               automask_margin = 0.0\nrelative_dsc_epsilon = false\nlocal_dsc_epsilon = false\n";
    let c = Config::from_toml_str(off).expect("reads");
    assert_eq!(c.loss, LossConfig::default());
    // What the old reader refused stays refused, naming the key.
    for (text, key) in [
        ("[loss]\nautomask_from = 100\n", "automask_from"),
        (
            "[loss]\nautomask = false\nautomask_dsc = true\n",
            "automask_dsc",
        ),
        (
            "[loss]\nrelative_dsc_epsilon = true\nlocal_dsc_epsilon = true\n",
            "local_dsc_epsilon",
        ),
    ] {
        let e = Config::from_toml_str(text).expect_err(text);
        assert!(e.contains(key), "{text}: {e}");
    }
    // `--set` and layers with old keys merge into today's table.
    let c = Config::default()
        .with_recipe("real-video")
        .and_then(|c| c.with_set("loss.automask_margin=0.2"))
        .expect("sets");
    let a = c.loss.automask.expect("on");
    assert_eq!((a.from, a.margin, a.dsc), (100, 0.2, true));
    let c = c.with_set("loss.automask=true").expect("sets");
    assert_eq!(c.loss.automask, Some(a), "true keeps the table as it is");
    let c = c.with_set("loss.automask=false").expect("sets");
    assert_eq!(c.loss.automask, None);
    let c = c.with_set("loss.automask.until=500").expect("sets");
    assert_eq!(
        c.loss.automask,
        Some(Automask {
            until: Some(500),
            ..Default::default()
        }),
        "a key of the table turns the auto-mask on"
    );
}

#[test]
fn set_changes_one_key_by_its_dotted_name_and_names_a_bad_one() {
    let c = Config::default()
        .with_set("train.learning_rate=5e-5")
        .and_then(|c| c.with_set("loss.automask.from = 10"))
        .and_then(|c| c.with_set("data.frame_stride=3"))
        .and_then(|c| c.with_set("data.val_split=splits/val files.txt"))
        .and_then(|c| c.with_set("data.augment.max_scale=1"))
        .expect("sets");
    assert_eq!(c.train.learning_rate, 5e-5);
    assert_eq!(c.loss.automask.map(|a| a.from), Some(10));
    assert_eq!(c.data.frame_stride, 3);
    // A value that is not TOML is taken as a string (a path here).
    assert_eq!(
        c.data.val_split.as_deref(),
        Some(std::path::Path::new("splits/val files.txt"))
    );
    assert_eq!(c.data.augment.max_scale, 1.0);
    // Everything else keeps its value.
    let mut expected = Config::default();
    expected.train.learning_rate = 5e-5;
    expected.loss.automask = Some(Automask {
        from: 10,
        ..Default::default()
    });
    expected.data.frame_stride = 3;
    expected.data.val_split = Some("splits/val files.txt".into());
    expected.data.augment.max_scale = 1.0;
    assert_eq!(c, expected);
    for (bad, named) in [
        ("train.learning_rat=1", "learning_rat"),
        ("trian.seed=1", "trian"),
        ("train.seed=fast", "train.seed"),
        ("train.seed", "KEY=VALUE"),
        ("train..seed=1", "dotted key"),
        ("train.seed.x=1", "train.seed"),
    ] {
        let e = Config::default().with_set(bad).expect_err(bad).to_string();
        assert!(e.contains(named), "{bad}: {e}");
    }
}

#[test]
fn split_files_need_kitti_raw_and_the_frame_stride_is_bounded() {
    let mut c = Config::default();
    c.data.val_split = Some("val.txt".into());
    let e = c.clone().resolve().expect_err("synthetic").to_string();
    assert!(
        e.contains("data.val_split") && e.contains("kitti-raw"),
        "{e}"
    );
    c.data.dataset = cbwloss::data::datasets::DatasetKind::KittiRaw;
    c.clone().resolve().expect("kitti-raw takes it");
    c.data.frame_stride = 0;
    let e = c.resolve().expect_err("stride 0").to_string();
    assert!(e.contains("data.frame_stride"), "{e}");
}

#[test]
fn recipes_layer_over_the_defaults_and_real_data_defaults_to_real_video() {
    use cbwloss::{data::datasets::DatasetKind, recipes};
    // Every shipped recipe parses, resolves, and says what it is for.
    for r in &recipes::RECIPES {
        let c = Config::default()
            .with_recipe(r.name)
            .unwrap_or_else(|e| panic!("{}: {e}", r.name));
        c.resolve().unwrap_or_else(|e| panic!("{}: {e}", r.name));
        assert!(!r.summary.is_empty());
    }
    // The paper's recipe is the built-in defaults, and the default on the built-in world.
    let paper = recipes::default_for(DatasetKind::Synthetic);
    assert_eq!(paper.name, "paper");
    assert_eq!(
        Config::default()
            .with_toml_layer(paper.toml, "paper")
            .unwrap(),
        Config::default()
    );
    // Real video gets the real-video recipe: auto-mask (with the DSC) after a 100-step
    // warm-up, a motion stride and a stricter static-frame filter.
    for kind in [
        DatasetKind::KittiRaw,
        DatasetKind::KittiOdom,
        DatasetKind::Ddad,
        DatasetKind::Folder,
    ] {
        assert_eq!(recipes::default_for(kind).name, "real-video");
    }
    let real = recipes::find("real-video").expect("shipped");
    let c = Config::default()
        .with_toml_layer(real.toml, "real-video")
        .unwrap();
    let a = c.loss.automask.expect("the auto-mask on");
    assert!(a.dsc);
    assert_eq!(a.from, 100);
    assert_eq!(c.data.motion_stride, 0.07);
    assert_eq!(
        c.data.static_threshold, 0.02,
        "a stricter static-frame filter"
    );
    // A layer merges table by table: a later file that sets one [loss] key keeps the rest.
    let c = c
        .with_toml_layer("[loss]\nmin_reprojection = true\n", "mine.toml")
        .unwrap();
    assert!(c.loss.automask == Some(a) && c.loss.min_reprojection);
    let e = c
        .with_toml_layer("[loss]\nautomsk = true\n", "mine.toml")
        .expect_err("typo")
        .to_string();
    assert!(e.contains("automsk") && e.contains("mine.toml"), "{e}");
    // An unknown name that is no file lists the recipes.
    let e = recipes::load("fast").expect_err("unknown").to_string();
    assert!(e.contains("paper") && e.contains("real-video"), "{e}");
}

#[test]
fn a_recipe_extends_its_base_and_a_cycle_is_refused() {
    use cbwloss::recipes;
    // long-run is the demo's budget with issue 15's additions: the demo's keys where it is
    // silent, its own where it speaks.
    let demo = Config::default().with_recipe("demo").expect("demo");
    let long = Config::default().with_recipe("long-run").expect("long-run");
    assert_eq!(long.train.learning_rate, demo.train.learning_rate);
    assert_eq!(long.train.weight_average, 0.99);
    assert_eq!((long.data.height, long.data.width), (64, 160));
    assert_eq!(long.train.max_steps, Some(4000));
    assert_eq!(long.loss.automask.and_then(|a| a.until), Some(3000));
    let names: Vec<String> = recipes::chain("long-run")
        .expect("chain")
        .into_iter()
        .map(|l| l.source)
        .collect();
    assert_eq!(names, ["demo", "long-run"]);
    // A file may extend a shipped recipe, or another file; a cycle is an error naming it.
    let dir = tempfile::tempdir().expect("tempdir");
    let (a, b) = (dir.path().join("a.toml"), dir.path().join("b.toml"));
    std::fs::write(
        &a,
        format!("extends = \"{}\"\n[train]\nseed = 7\n", b.display()),
    )
    .unwrap();
    std::fs::write(
        &b,
        "extends = \"long-run\"\n[train]\nseed = 3\nbeta1 = 0.8\n",
    )
    .unwrap();
    let c = Config::default()
        .with_recipe(a.to_str().unwrap())
        .expect("a <- b <- long-run <- demo");
    assert_eq!((c.train.seed, c.train.beta1), (7, 0.8));
    assert_eq!(c.train.max_steps, Some(4000));
    std::fs::write(&b, format!("extends = \"{}\"\n", a.display())).unwrap();
    let e = Config::default()
        .with_recipe(a.to_str().unwrap())
        .expect_err("cycle")
        .to_string();
    assert!(e.contains("extends itself"), "{e}");
    std::fs::write(&b, "extends = 3\n").unwrap();
    let e = Config::default()
        .with_recipe(b.to_str().unwrap())
        .expect_err("not a name")
        .to_string();
    assert!(e.contains("extends") && e.contains("b.toml"), "{e}");
}

#[test]
fn a_preset_brings_its_weights_and_one_weight_can_be_set_on_top() {
    use cbwloss::losses::Preset;
    // One weight over the preset's others.
    let c = Config::default()
        .with_set("loss.weights.dsc_tgt=0.2")
        .expect("one weight");
    let mut expected = Preset::Full.weights();
    expected.dsc_tgt = 0.2;
    assert_eq!(c.loss.resolved_weights(), expected);
    // A new preset drops explicit weights, by --set and by a layer that names no weights.
    let c2 = c.with_set("loss.preset=baseline").expect("preset");
    assert_eq!(c2.loss.resolved_weights(), Preset::Baseline.weights());
    let c3 = c
        .with_toml_layer("[loss]\npreset = \"lp-bi\"\n", "mine.toml")
        .expect("layer");
    assert_eq!(c3.loss.resolved_weights(), Preset::LpBi.weights());
    // The monodepth2-like recipe names its weights and keeps them.
    let md2 = Config::default()
        .with_recipe("monodepth2-like")
        .expect("recipe");
    let w = md2.loss.resolved_weights();
    assert_eq!(
        (w.photo_tgt, w.photo_ref, w.smooth_depth_tgt),
        (1.0, 0.0, 0.001)
    );
}

/// `LossWeights::KEYS`, which error messages name, are the keys `[loss.weights]` reads, in the
/// paper's column order.
#[test]
fn the_weight_keys_are_the_keys_of_the_table() {
    let row: [f64; 14] = std::array::from_fn(|i| i as f64);
    let value = serde_json::to_value(LossWeights::from_row(row)).expect("serialises");
    for (i, key) in LossWeights::KEYS.iter().enumerate() {
        assert_eq!(value[*key], serde_json::json!(i as f64), "{key}");
    }
    assert_eq!(value.as_object().map(|o| o.len()), Some(14));
}

/// The memory estimates that refuse sizes the machine cannot hold stay within 15 % above the
/// peaks they were fitted to (`cbwloss::memory`'s measurements, 2026-12-24) and never below
/// them: an estimate must not refuse what fits, nor let through what does not.
#[test]
fn memory_estimates_bound_the_measured_peaks() {
    use cbwloss::memory::{inference_bytes, training_bytes};
    let mb = |b: u128| b as f64 / 1e6;
    for (h, w, measured) in [(64, 160, 632.0), (128, 416, 830.0), (256, 832, 2475.0)] {
        let e = mb(training_bytes(h, w, 2, 3));
        assert!(
            e >= measured && e <= 1.15 * measured,
            "training {h}x{w}: {e} MB against {measured} measured"
        );
    }
    for (h, w, measured) in [(512, 1664, 385.0), (1024, 3328, 1097.0)] {
        let e = mb(inference_bytes(h, w));
        assert!(
            e >= measured && e <= 1.15 * measured,
            "inference {h}x{w}: {e} MB against {measured} measured"
        );
    }
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(256))]

    /// A full configuration's TOML with bytes changed and cut: never a panic; refused with the
    /// line or the dotted key named, or read as a valid configuration that writes and reads
    /// back to itself.
    #[test]
    fn a_mutated_config_is_refused_naming_the_line_or_key_or_round_trips(
        flips in proptest::collection::vec((0.0f64..1.0, proptest::num::u8::ANY), 0..4),
        cut in 0.0f64..1.5,
    ) {
        let mut bytes = Config::default().resolve().expect("valid").to_toml().into_bytes();
        for (at, v) in flips {
            let i = ((bytes.len() as f64 * at) as usize).min(bytes.len() - 1);
            bytes[i] = v;
        }
        if cut < 1.0 {
            bytes.truncate((bytes.len() as f64 * cut) as usize);
        }
        let text = String::from_utf8_lossy(&bytes);
        let names_a_key = |m: &str| {
            m.split(|c: char| !(c.is_ascii_alphanumeric() || c == '_' || c == '.'))
                .any(|w| w.contains('.') && w.split('.').all(|p| !p.is_empty() && p.chars().next().is_some_and(|c| c.is_ascii_lowercase())))
        };
        match Config::from_toml_str(&text) {
            Err(m) => proptest::prop_assert!(m.contains("line") || names_a_key(&m), "{m}"),
            Ok(c) => match c.resolve() {
                Err(e) => {
                    let m = e.to_string();
                    proptest::prop_assert!(names_a_key(&m), "the key is named: {m}");
                }
                Ok(c) => {
                    let back = Config::from_toml_str(&c.to_toml())
                        .map_err(proptest::test_runner::TestCaseError::fail)?
                        .resolve()
                        .map_err(|e| proptest::test_runner::TestCaseError::fail(e.to_string()))?;
                    proptest::prop_assert_eq!(back, c);
                }
            },
        }
    }
}
