//! Loss terms with hand-derivable values.

use cbwloss::{
    geometry::{pose_vec_to_mat, Intrinsics},
    losses::{
        depth_structure::{adaptive_weights, depth_diff},
        feature_perception::feature_error,
        occlusion::{occlusion_mask, valid_weight, OCCLUSION_ALPHA1, OCCLUSION_ALPHA2},
        photometric::{photometric_error, SSIM_WEIGHT},
        reduce::masked_mean,
        smoothness::{edge_aware_smoothness, edge_aware_smoothness_reference, mean_normalised},
        Automask, AutomaskPhase, CbwLoss, LossConfig, LossInputs, LossWeights, Preset,
        SmoothnessOn, TermName, ERF_EPSILON,
    },
};

use crate::common::*;

fn image(seed: u64, b: usize, h: usize, w: usize) -> burn::tensor::Tensor<B, 4> {
    tensor(
        pseudo_random(b * 3 * h * w, seed)
            .iter()
            .map(|v| *v as f32)
            .collect(),
        [b, 3, h, w],
    )
}

#[test]
fn identical_images_give_photometric_error_one_minus_alpha_times_eps() {
    let img = image(1, 2, 6, 7);
    let err = to_vec(photometric_error(img.clone(), img));
    let expected = (1.0 - SSIM_WEIGHT) * ERF_EPSILON; // SSIM = 1, ERF(a, a) = ε
    assert!(
        err.iter().all(|e| (e - expected).abs() < tol::LOSS_F32),
        "{:?}",
        &err[..4]
    );
}

#[test]
fn photometric_error_grows_with_the_difference() {
    let a = image(1, 1, 6, 7);
    let b = a.clone() + 0.1;
    let c = a.clone() + 0.3;
    let eb = scalar(photometric_error(a.clone(), b).mean());
    let ec = scalar(photometric_error(a, c).mean());
    assert!(eb > (1.0 - SSIM_WEIGHT) * ERF_EPSILON && ec > eb);
}

#[test]
fn consistent_flows_are_not_occluded_and_opposite_ones_are() {
    let (h, w) = (3, 4);
    let n = h * w;
    let v: Vec<f32> = pseudo_random(2 * n, 7)
        .iter()
        .map(|x| (x * 10.0 - 5.0) as f32)
        .collect();
    let flow = tensor(v.clone(), [1, 2, h, w]);
    let back = tensor(v.iter().map(|x| -x).collect(), [1, 2, h, w]);
    assert_eq!(
        to_vec(occlusion_mask(flow.clone(), back)),
        vec![0.0; n],
        "u_b + û_f = 0 everywhere"
    );
    // The same flow both ways disagrees by 2|u|, far above α1·2|u|² + α2 for |u| >> 1.
    let big = tensor(vec![6.0; 2 * n], [1, 2, h, w]);
    assert_eq!(to_vec(occlusion_mask(big.clone(), big)), vec![1.0; n]);
}

#[test]
fn occlusion_threshold_is_alpha1_norms_plus_alpha2() {
    // u_b = (a, 0), û_f = 0: occluded iff a² >= α1·a² + α2, i.e. a >= sqrt(α2 / (1 - α1)).
    let edge = (OCCLUSION_ALPHA2 / (1.0 - OCCLUSION_ALPHA1)).sqrt();
    for (a, expected) in [(edge * 0.99, 0.0), (edge * 1.01, 1.0)] {
        let flow = tensor(vec![a as f32, 0.0], [1, 2, 1, 1]);
        let zero = tensor(vec![0.0, 0.0], [1, 2, 1, 1]);
        assert_eq!(
            to_vec(occlusion_mask(flow, zero)),
            vec![expected],
            "a = {a}"
        );
    }
    let m = to_vec(valid_weight(tensor(vec![0.0, 1.0], [1, 1, 1, 2]), 1.0));
    assert_eq!(m, vec![1.0, 0.0]);
}

#[test]
fn equal_depths_give_eps_over_two_d() {
    let d: Vec<f32> = vec![0.5, 2.0, 10.0, 80.0];
    let t = tensor(d.clone(), [1, 1, 2, 2]);
    let diff = to_vec(depth_diff(t.clone(), t));
    for (x, d) in diff.iter().zip(&d) {
        let expected = ERF_EPSILON / (2.0 * *d as f64);
        assert!((x - expected).abs() < 1e-7, "{x} vs {expected}");
    }
    // ERF(4, 2) / 6 = sqrt(4 + ε²) / 6, and W_aw = 1 - λ·diff.
    let diff = to_vec(depth_diff(
        tensor(vec![4.0], [1, 1, 1, 1]),
        tensor(vec![2.0], [1, 1, 1, 1]),
    ));
    let expected = (4.0 + ERF_EPSILON * ERF_EPSILON).sqrt() / 6.0;
    assert!((diff[0] - expected).abs() < 1e-6);
    let w = to_vec(adaptive_weights(tensor(vec![0.25], [1, 1, 1, 1]), 0.5));
    assert!((w[0] - 0.875).abs() < 1e-7);
}

#[test]
fn smoothness_of_a_ramp_on_a_flat_image_is_its_slope() {
    // x = column index (slope 1 along x, 0 along y), constant image (weights e^0 = 1):
    // mean |∂x| = 1 over the W-1 differences, mean |∂y| = 0.
    let (h, w) = (4, 5);
    let ramp = tensor((0..h * w).map(|i| (i % w) as f32).collect(), [1, 1, h, w]);
    let flat = tensor(vec![0.5; 3 * h * w], [1, 3, h, w]);
    let (v, map) = edge_aware_smoothness_reference(ramp.clone(), flat.clone());
    assert!((scalar(v) - 1.0).abs() < 1e-6);
    assert!((scalar(edge_aware_smoothness(ramp, flat.clone())) - 1.0).abs() < 1e-6);
    assert_eq!(map.dims(), [1, 1, h, w]);
    let zero = edge_aware_smoothness(tensor(vec![3.0; h * w], [1, 1, h, w]), flat);
    assert!(scalar(zero).abs() < 1e-9);
    // An image edge damps the penalty by e^{-|∂I|}.
    let mut edge_img = vec![0.0f32; 3 * h * w];
    for c in 0..3 {
        for y in 0..h {
            for x in 3..w {
                edge_img[c * h * w + y * w + x] = 1.0;
            }
        }
    }
    let step = tensor(
        (0..h * w)
            .map(|i| if i % w >= 3 { 1.0 } else { 0.0 })
            .collect(),
        [1, 1, h, w],
    );
    let edge_img = tensor(edge_img, [1, 3, h, w]);
    let expected = (-1.0f64).exp() / (w - 1) as f64; // one unit step per row, weight e^-1
    let damped = edge_aware_smoothness(step.clone(), edge_img.clone());
    assert!((scalar(damped) - expected).abs() < 1e-6);
    let (damped, _) = edge_aware_smoothness_reference(step, edge_img);
    assert!((scalar(damped) - expected).abs() < 1e-6);
    let norm = to_vec(mean_normalised(tensor(vec![1.0, 3.0], [1, 1, 1, 2])));
    assert_eq!(norm, vec![0.5, 1.5]);
}

#[test]
fn masked_mean_ignores_masked_pixels_and_never_divides_by_zero() {
    let map = tensor(vec![1.0, 2.0, 3.0, 100.0], [1, 1, 2, 2]);
    let mask = tensor(vec![1.0, 1.0, 1.0, 0.0], [1, 1, 2, 2]);
    assert!((scalar(masked_mean(map.clone(), mask)) - 2.0).abs() < 1e-6);
    let none = tensor(vec![0.0; 4], [1, 1, 2, 2]);
    let v = scalar(masked_mean(map, none));
    assert_eq!(v, 0.0);
    let f = tensor(vec![0.2; 8], [1, 2, 2, 2]);
    assert_eq!(to_vec(feature_error(f.clone(), f)), vec![0.0; 4]);
}

/// Identical frames, identity poses and constant depth: every term has a closed form.
fn static_inputs(h: usize, w: usize, d: f32) -> LossInputs<B> {
    let img = image(3, 1, h, w);
    let depth = tensor(vec![d; h * w], [1, 1, h, w]);
    let feat = tensor(
        pseudo_random(4 * (h / 2) * (w / 2), 9)
            .iter()
            .map(|v| *v as f32)
            .collect(),
        [1, 4, h / 2, w / 2],
    );
    let (k, k_inv) = Intrinsics::batch_tensors::<B>(&[Intrinsics::new(8.0, 8.0, 3.5, 2.5)], &dev());
    let eye = pose_vec_to_mat(tensor(vec![0.0; 6], [1, 6]));
    LossInputs {
        tgt_image: img.clone(),
        ref_images: vec![img.clone(), img],
        tgt_depth: vec![depth.clone(); 3],
        ref_depth: vec![vec![depth.clone(); 3], vec![depth; 3]],
        tgt_features: feat.clone(),
        ref_features: vec![feat.clone(), feat],
        k,
        k_inv,
        tgt_to_ref: vec![eye.clone(), eye.clone()],
        ref_to_tgt: vec![eye.clone(), eye],
    }
}

#[test]
fn full_loss_on_a_static_identical_snippet_has_closed_form_terms() {
    let d = 4.0;
    let mut weights = Preset::Full.weights();
    weights.smooth_feat_tgt = 0.0; // random features are not smooth; everything else is closed-form
    weights.smooth_feat_ref = 0.0;
    let out = CbwLoss::new(weights).forward(&static_inputs(6, 8, d));
    let get = |t: TermName| scalar(out.breakdown.get(t).expect("term computed").clone());
    let photo = (1.0 - SSIM_WEIGHT) * ERF_EPSILON;
    let dd = ERF_EPSILON / (2.0 * d as f64);
    let aw = 1.0 - dd; // λ_aw = 1
                       // Two references, each weighted by W_aw (no occlusion: flows are zero).
    assert!((get(TermName::PhotoTgt) - 2.0 * photo * aw).abs() < 1e-6);
    assert!((get(TermName::PhotoRef) - 2.0 * photo * aw).abs() < 1e-6);
    assert!((get(TermName::DscTgt) - 2.0 * 0.5 * dd).abs() < 1e-6);
    assert!((get(TermName::DscRef) - 2.0 * 0.5 * dd).abs() < 1e-6);
    assert!(get(TermName::FeatTgt).abs() < 1e-6 && get(TermName::FeatRef).abs() < 1e-6);
    assert!(
        get(TermName::SmoothDepthTgt).abs() < 1e-9 && get(TermName::SmoothDepthRef).abs() < 1e-9
    );
    assert!(out.breakdown.get(TermName::SmoothFeatTgt).is_none());
    let sum: f64 = out.breakdown.iter().map(|(_, t)| scalar(t.clone())).sum();
    assert!((scalar(out.breakdown.total.clone()) - sum).abs() < 1e-6);
}

#[test]
fn zero_weights_skip_their_terms_entirely() {
    // Baseline needs neither reference depth nor reference features: leave them out, and the
    // loss must not touch them (it would panic).
    let mut x = static_inputs(6, 8, 3.0);
    x.ref_depth.clear();
    x.ref_features.clear();
    let w = Preset::Baseline.weights();
    assert!(!w.needs_reference_depth());
    let out = CbwLoss::new(w).forward(&x);
    let names: Vec<_> = out.breakdown.iter().map(|(n, _)| n).collect();
    assert_eq!(names, vec![TermName::PhotoTgt, TermName::SmoothDepthTgt]);
    let zero = LossWeights::from_row([0.0; 14]);
    let out = CbwLoss::new(zero).forward(&x);
    assert_eq!(out.breakdown.iter().count(), 0);
    assert_eq!(scalar(out.breakdown.total), 0.0);
}

#[test]
fn maps_are_collected_at_the_finest_scale() {
    let mut loss = CbwLoss::new(Preset::Full.weights());
    loss.collect_maps = true;
    let out = loss.forward(&static_inputs(6, 8, 2.0));
    assert_eq!(out.tgt_maps.len(), 2);
    assert_eq!(out.ref_maps.len(), 2);
    let m = &out.tgt_maps[0];
    assert_eq!(m.photometric.as_ref().map(|t| t.dims()), Some([1, 1, 6, 8]));
    assert_eq!(
        to_vec(m.occlusion.clone().expect("occlusion map")),
        vec![0.0; 48]
    );
    assert!(m.adaptive_weights.is_some() && m.depth_diff.is_some() && m.synthesized.is_some());
}

/// One term of `loss` on `x`, on the host.
fn term(loss: &CbwLoss, x: &LossInputs<B>, name: TermName) -> f64 {
    scalar(loss.forward(x).breakdown.get(name).expect("term").clone())
}

/// The loss with `options` on top of the full preset (feature smoothness off: random features
/// are not smooth, and these tests look at the photometric terms).
fn full_with(options: LossConfig) -> CbwLoss {
    let mut weights = Preset::Full.weights();
    weights.smooth_feat_tgt = 0.0;
    weights.smooth_feat_ref = 0.0;
    CbwLoss::with_options(weights, options)
}

#[test]
fn automask_replaces_pixels_the_unwarped_reference_explains_by_the_identity_error() {
    // Identical frames, identity poses: the warped error equals the identity error at every
    // pixel, so with auto-masking each pixel contributes the identity error (1 - α)·ε, which
    // the adaptive weights (< 1 at this depth) do not scale; without it, the weighted error.
    let d = 0.1;
    let x = static_inputs(6, 8, d);
    let get = |loss: &CbwLoss, t: TermName| term(loss, &x, t);
    let plain = full_with(LossConfig::default());
    let masked = full_with(LossConfig {
        automask: Some(Automask::default()),
        ..Default::default()
    });
    let floor = (1.0 - SSIM_WEIGHT) * ERF_EPSILON;
    let aw = 1.0 - ERF_EPSILON / (2.0 * d as f64);
    for t in [TermName::PhotoTgt, TermName::PhotoRef] {
        assert!(
            (get(&plain, t) - 2.0 * floor * aw).abs() < tol::LOSS_F32,
            "{t:?} plain"
        );
        assert!(
            (get(&masked, t) - 2.0 * floor).abs() < tol::LOSS_F32,
            "{t:?} masked"
        );
    }
    assert!((get(&plain, TermName::DscTgt) - get(&masked, TermName::DscTgt)).abs() < 1e-9);
}

#[test]
fn automask_dsc_leaves_the_automasked_pixels_out_of_the_depth_structure_consistency() {
    // Identical frames and a sideways translation: every warped error is above the identity
    // error (the warp blurs), so the auto-mask takes every pixel. The DSC (ε > 0, so positive
    // wherever it is evaluated) stays with `automask` alone and vanishes with `automask_dsc`.
    let mut x = static_inputs(6, 8, 4.0);
    let shift = pose_vec_to_mat(tensor(vec![0.15, 0.0, 0.0, 0.0, 0.0, 0.0], [1, 6]));
    let back = pose_vec_to_mat(tensor(vec![-0.15, 0.0, 0.0, 0.0, 0.0, 0.0], [1, 6]));
    x.tgt_to_ref = vec![shift.clone(), shift];
    x.ref_to_tgt = vec![back.clone(), back];
    let automask_only = full_with(LossConfig {
        automask: Some(Automask::default()),
        ..Default::default()
    });
    let with_dsc = full_with(LossConfig {
        automask: Some(Automask {
            dsc: true,
            ..Default::default()
        }),
        ..Default::default()
    });
    for t in [TermName::DscTgt, TermName::DscRef] {
        let (kept, masked) = (term(&automask_only, &x, t), term(&with_dsc, &x, t));
        assert!(kept > 1e-4, "{t:?} with the auto-mask alone: {kept}");
        assert!(masked.abs() < 1e-12, "{t:?} with automask_dsc: {masked}");
    }
}

#[test]
fn automask_min_flow_keeps_the_pixels_whose_rigid_flow_is_below_the_gate() {
    // Identical frames, a sideways translation of 0.15 at depth 4 with fx = 8: every pixel's
    // rigid flow is fx·tx/z = 0.3 px and its warped error is above the identity error, so the
    // auto-mask takes every pixel. A gate above 0.3 px keeps them all (the loss without the
    // auto-mask), a gate below it changes nothing (the plain auto-mask).
    let mut x = static_inputs(6, 8, 4.0);
    let shift = pose_vec_to_mat(tensor(vec![0.15, 0.0, 0.0, 0.0, 0.0, 0.0], [1, 6]));
    let back = pose_vec_to_mat(tensor(vec![-0.15, 0.0, 0.0, 0.0, 0.0, 0.0], [1, 6]));
    x.tgt_to_ref = vec![shift.clone(), shift];
    x.ref_to_tgt = vec![back.clone(), back];
    let with = |automask: bool, min_flow: f64| {
        full_with(LossConfig {
            automask: automask.then_some(Automask {
                dsc: true,
                min_flow,
                ..Default::default()
            }),
            ..Default::default()
        })
    };
    let (plain, masked) = (with(false, 0.0), with(true, 0.0));
    let (above, below) = (with(true, 0.5), with(true, 0.2));
    for t in [
        TermName::PhotoTgt,
        TermName::PhotoRef,
        TermName::DscTgt,
        TermName::DscRef,
    ] {
        let (p, m) = (term(&plain, &x, t), term(&masked, &x, t));
        assert!(
            (p - m).abs() > 1e-5,
            "{t:?}: the auto-mask must change the term"
        );
        assert!(
            (term(&above, &x, t) - p).abs() < tol::LOSS_F32,
            "{t:?}: a gate above the flow keeps every pixel"
        );
        assert!(
            (term(&below, &x, t) - m).abs() < tol::LOSS_F32,
            "{t:?}: a gate below the flow changes nothing"
        );
    }
}

#[test]
fn automask_far_quantile_keeps_the_pixels_beyond_the_images_depth_quantile() {
    // Identical frames and a sideways translation of 0.15 with fx = 8 over a depth map whose
    // left half is at 2 and right half at 8: rigid flows of 0.6 and 0.15 px, and every warped
    // error above the identity error, so the plain auto-mask takes every pixel. The far
    // quantile 0.5 keeps exactly the far half, as a flow gate of 0.3 px does here; the
    // result differs from both the plain auto-mask and the loss without it.
    let (h, w) = (6, 8);
    let mut x = static_inputs(h, w, 4.0);
    let halves: Vec<f32> = (0..h * w)
        .map(|i| if i % w < w / 2 { 2.0 } else { 8.0 })
        .collect();
    let depth = tensor(halves, [1, 1, h, w]);
    x.tgt_depth = vec![depth.clone(); 3];
    x.ref_depth = vec![vec![depth.clone(); 3], vec![depth; 3]];
    let shift = pose_vec_to_mat(tensor(vec![0.15, 0.0, 0.0, 0.0, 0.0, 0.0], [1, 6]));
    let back = pose_vec_to_mat(tensor(vec![-0.15, 0.0, 0.0, 0.0, 0.0, 0.0], [1, 6]));
    x.tgt_to_ref = vec![shift.clone(), shift];
    x.ref_to_tgt = vec![back.clone(), back];
    let with = |automask: bool, min_flow: f64, far_quantile: f64| {
        // The far quantile applies in the auto-mask's released phase (from `until` on).
        full_with(LossConfig {
            automask: automask.then_some(Automask {
                dsc: true,
                min_flow,
                until: Some(1),
                release_quantile: far_quantile,
                ..Default::default()
            }),
            ..Default::default()
        })
        .in_phase(AutomaskPhase::Released)
    };
    let (plain, masked) = (with(false, 0.0, 0.0), with(true, 0.0, 0.0));
    let (far, gate) = (with(true, 0.0, 0.5), with(true, 0.3, 0.0));
    for t in [
        TermName::PhotoTgt,
        TermName::PhotoRef,
        TermName::DscTgt,
        TermName::DscRef,
    ] {
        let (p, m, f) = (term(&plain, &x, t), term(&masked, &x, t), term(&far, &x, t));
        assert!(
            (f - m).abs() > 1e-5 && (f - p).abs() > 1e-5,
            "{t:?}: the far half kept, the near half masked ({f} against {m} and {p})"
        );
        assert!(
            (f - term(&gate, &x, t)).abs() < tol::LOSS_F32,
            "{t:?}: the far half is the half the 0.3 px gate keeps"
        );
    }
}

#[test]
fn automask_margin_keeps_the_pixels_whose_warped_error_is_within_the_margin() {
    // Unrelated textured frames: the identity error is well above 0 everywhere and the warped
    // error is above it on part of the pixels, so the plain auto-mask masks those. A margin
    // larger than any ratio of the two errors keeps every pixel (the loss without the
    // auto-mask); a margin of 0 is the plain auto-mask; one in between masks fewer pixels.
    let (h, w) = (8, 12);
    let mut x = static_inputs(h, w, 3.0);
    x.tgt_image = image(51, 1, h, w);
    x.ref_images = vec![image(52, 1, h, w), image(53, 1, h, w)];
    let shift = pose_vec_to_mat(tensor(vec![0.05, 0.0, 0.0, 0.0, 0.0, 0.0], [1, 6]));
    let back = pose_vec_to_mat(tensor(vec![-0.05, 0.0, 0.0, 0.0, 0.0, 0.0], [1, 6]));
    x.tgt_to_ref = vec![shift.clone(), shift];
    x.ref_to_tgt = vec![back.clone(), back];
    let with = |automask: bool, margin: f64| {
        full_with(LossConfig {
            automask: automask.then_some(Automask {
                dsc: true,
                margin,
                ..Default::default()
            }),
            ..Default::default()
        })
    };
    let (plain, masked) = (with(false, 0.0), with(true, 0.0));
    let (wide, some) = (with(true, 1e6), with(true, 0.02));
    for t in [TermName::PhotoTgt, TermName::PhotoRef, TermName::DscTgt] {
        let (p, m) = (term(&plain, &x, t), term(&masked, &x, t));
        assert!(
            (p - m).abs() > 1e-5,
            "{t:?}: the auto-mask must change the term"
        );
        assert!(
            (term(&wide, &x, t) - p).abs() < tol::LOSS_F32,
            "{t:?}: a margin above every error ratio keeps every pixel"
        );
        let between = term(&some, &x, t);
        assert!(
            (between - m).abs() > 1e-7 && (between - p).abs() > 1e-7,
            "{t:?}: a margin of 0.02 keeps some of the masked pixels ({between} against {m} and {p})"
        );
    }
}

#[test]
fn automask_dsc_counts_masked_pixels_as_zeros_of_the_mean_over_every_in_view_pixel() {
    // A textured target, two other textured references and a small sideways shift: the
    // auto-mask keeps part of the pixels. Only the DSC is weighted, one scale. The term must
    // be Σ_refs w · Σ(dd · keep · valid) / Σ valid, with keep = [warped error < identity
    // error] (from the loss's own maps), not the mean over the kept pixels alone.
    let (h, w) = (8, 12);
    let mut x = static_inputs(h, w, 3.0);
    x.tgt_image = image(41, 1, h, w);
    x.ref_images = vec![image(42, 1, h, w), image(43, 1, h, w)];
    x.tgt_depth.truncate(1);
    for d in &mut x.ref_depth {
        d.truncate(1);
    }
    let shift = pose_vec_to_mat(tensor(vec![0.05, 0.0, 0.0, 0.0, 0.0, 0.0], [1, 6]));
    x.tgt_to_ref = vec![shift.clone(), shift];
    let mut weights = LossWeights::from_row([0.0; 14]);
    weights.photo_tgt = 1.0; // the photometric maps (and so the keep test) need it on
    weights.dsc_tgt = 0.5;
    let mut loss = CbwLoss::with_options(
        weights,
        LossConfig {
            automask: Some(Automask {
                dsc: true,
                ..Default::default()
            }),
            ..Default::default()
        },
    );
    loss.collect_maps = true;
    let out = loss.forward(&x);
    let got = scalar(out.breakdown.get(TermName::DscTgt).expect("DSC").clone());
    let (mut want, mut kept_only) = (0.0, 0.0);
    let mut kept_fraction = Vec::new();
    for m in &out.tgt_maps {
        let i = m.reference;
        let id = to_vec(photometric_error(
            x.tgt_image.clone(),
            x.ref_images[i].clone(),
        ));
        let err = to_vec(m.photometric.clone().expect("photometric map"));
        let dd = to_vec(m.depth_diff.clone().expect("depth difference map"));
        let valid = to_vec(m.valid.clone());
        let keep: Vec<f64> = err.iter().zip(&id).map(|(e, i)| f64::from(e < i)).collect();
        let n_valid: f64 = valid.iter().sum();
        let n_kept: f64 = keep.iter().zip(&valid).map(|(k, v)| k * v).sum();
        let sum: f64 = (0..dd.len()).map(|p| dd[p] * keep[p] * valid[p]).sum();
        want += 0.5 * sum / n_valid;
        kept_only += 0.5 * sum / n_kept.max(1.0);
        kept_fraction.push(n_kept / n_valid);
    }
    assert_eq!(out.tgt_maps.len(), 2, "one map per reference");
    assert!(
        kept_fraction.iter().all(|&f| f > 0.05 && f < 0.95),
        "the case must keep part of the pixels: {kept_fraction:?}"
    );
    assert!(
        (got - want).abs() < tol::LOSS_F32 * want.max(1.0),
        "DSC {got} against the mean over every in-view pixel {want}"
    );
    assert!(
        (got - kept_only).abs() > 10.0 * tol::LOSS_F32,
        "the case must tell the two means apart ({got} vs {kept_only})"
    );
}

#[test]
fn automasked_pixels_pass_no_gradient_to_the_depth() {
    // Identical frames and a sideways translation: the warp shifts the reference by a fraction
    // of a pixel, which blurs it, so every warped error is above the identity error. The
    // auto-mask then takes the identity error everywhere: the target photometric term has no
    // gradient with respect to the depth, while without the mask it has one.
    let grad_norm = |automask: bool| {
        let mut x = static_inputs(6, 8, 4.0);
        let depth = x.tgt_depth[0].clone().require_grad();
        x.tgt_depth = vec![depth.clone()];
        let shift = pose_vec_to_mat(tensor(vec![0.15, 0.0, 0.0, 0.0, 0.0, 0.0], [1, 6]));
        x.tgt_to_ref = vec![shift.clone(), shift];
        let mut weights = LossWeights::from_row([0.0; 14]);
        weights.photo_tgt = 1.0;
        let loss = CbwLoss::with_options(
            weights,
            LossConfig {
                automask: automask.then_some(Automask::default()),
                ..Default::default()
            },
        );
        let grads = loss.forward(&x).breakdown.total.backward();
        // No gradient at all (None) counts as zero.
        let g = depth.grad(&grads).map(to_vec).unwrap_or_default();
        g.iter().map(|v| v * v).sum::<f64>().sqrt()
    };
    assert!(
        grad_norm(false) > 1e-6,
        "the warped error depends on the depth"
    );
    assert_eq!(grad_norm(true), 0.0);
}

#[test]
fn min_reprojection_takes_the_better_reference_per_pixel() {
    // Reference 0 is the target itself (its error is the floor (1 - α)·ε everywhere),
    // reference 1 is unrelated noise: the per-pixel minimum keeps reference 0 alone, weighted
    // as the sum over the two references it replaces (2·floor), while the sum adds reference
    // 1's larger error.
    let d = 4.0;
    let mut x = static_inputs(6, 8, d);
    x.ref_images[1] = image(11, 1, 6, 8);
    let aw = 1.0 - ERF_EPSILON / (2.0 * d as f64); // λ_aw = 1, equal depths
    let floor = (1.0 - SSIM_WEIGHT) * ERF_EPSILON * aw;
    let photo_tgt = |o: LossConfig| term(&full_with(o), &x, TermName::PhotoTgt);
    let min = photo_tgt(LossConfig {
        min_reprojection: true,
        ..Default::default()
    });
    assert!((min - 2.0 * floor).abs() < 1e-6, "min {min} vs 2·{floor}");
    assert!(photo_tgt(LossConfig::default()) > 2.0 * floor + 0.05);
    // With the auto-mask too: reference 0 also explains every pixel unwarped (monodepth2's
    // test compares the two minima), so every pixel takes that identity error, unweighted.
    let both = photo_tgt(LossConfig {
        min_reprojection: true,
        automask: Some(Automask::default()),
        ..Default::default()
    });
    assert!((both - 2.0 * floor / aw).abs() < 1e-6, "{both}");
    // Where the references agree, the minimum is the sum it replaces.
    let agree = static_inputs(6, 8, d);
    let on_agree = |o: LossConfig| term(&full_with(o), &agree, TermName::PhotoTgt);
    let (sum, min) = (
        on_agree(LossConfig::default()),
        on_agree(LossConfig {
            min_reprojection: true,
            ..Default::default()
        }),
    );
    assert!((sum - min).abs() < 1e-6, "sum {sum} vs min {min}");
}

#[test]
fn smoothness_on_disparity_normalises_the_inverse_depth() {
    // Depth columns 1, 2, 3 on a flat image (edge weights 1), rows equal: mean-normalised depth
    // [1/2, 1, 3/2] has mean |∂x| 1/2; mean-normalised disparity [1, 1/2, 1/3] / (11/18) has
    // mean |∂x| (2/3) / (2 · 11/18) = 6/11.
    let (h, w) = (2, 3);
    let depth = tensor(vec![1.0, 2.0, 3.0, 1.0, 2.0, 3.0], [1, 1, h, w]);
    let img = tensor(vec![0.5; 3 * h * w], [1, 3, h, w]);
    let mut x = static_inputs(2, 4, 1.0);
    x.tgt_image = img.clone();
    x.ref_images = vec![img];
    x.tgt_depth = vec![depth];
    let mut weights = LossWeights::from_row([0.0; 14]);
    weights.smooth_depth_tgt = 1.0;
    let smooth = |on: SmoothnessOn| {
        let loss = CbwLoss::with_options(
            weights,
            LossConfig {
                smoothness_on: on,
                ..Default::default()
            },
        );
        term(&loss, &x, TermName::SmoothDepthTgt)
    };
    assert!((smooth(SmoothnessOn::Depth) - 0.5).abs() < tol::LOSS_F32);
    assert!((smooth(SmoothnessOn::Disparity) - 6.0 / 11.0).abs() < tol::LOSS_F32);
}

#[test]
fn the_relative_dsc_epsilon_makes_the_depth_difference_scale_invariant() {
    use cbwloss::losses::depth_structure::depth_diff_relative;
    let a = tensor(vec![2.0, 5.0, 10.0, 40.0], [1, 1, 2, 2]);
    let b = tensor(vec![2.0, 4.0, 12.0, 40.0], [1, 1, 2, 2]);
    let m = tensor(vec![3.0], [1, 1, 1, 1]);
    let base = to_vec(depth_diff_relative(a.clone(), b.clone(), m.clone()));
    let scaled = to_vec(depth_diff_relative(
        a.clone() * 7.0,
        b.clone() * 7.0,
        m * 7.0,
    ));
    assert!(
        max_abs_diff(&base, &scaled) < 1e-6,
        "{base:?} vs {scaled:?}"
    );
    // Equal depths: ε·m / (2d); with m = 1 it is the paper's absolute form.
    assert!((base[0] - ERF_EPSILON * 3.0 / 4.0).abs() < 1e-6);
    let one = to_vec(depth_diff_relative(
        a.clone(),
        b.clone(),
        tensor(vec![1.0], [1, 1, 1, 1]),
    ));
    assert!(max_abs_diff(&one, &to_vec(depth_diff(a, b))) < 1e-6);
}

#[test]
fn the_local_dsc_epsilon_is_a_charbonnier_of_the_relative_difference_with_no_push_at_agreement() {
    use cbwloss::losses::depth_structure::depth_diff_local;
    let a = tensor(vec![2.0, 5.0, 10.0, 40.0], [1, 1, 2, 2]);
    let b = tensor(vec![2.0, 4.0, 12.0, 40.0], [1, 1, 2, 2]);
    let got = to_vec(depth_diff_local(a.clone(), b.clone()));
    // sqrt(r² + (ε/2)²) with r = (a - b)/(a + b), pixel by pixel.
    let want: Vec<f64> = [(2.0, 2.0), (5.0, 4.0), (10.0, 12.0), (40.0, 40.0)]
        .iter()
        .map(|&(x, y): &(f64, f64)| {
            let r = (x - y) / (x + y);
            (r * r + (ERF_EPSILON / 2.0).powi(2)).sqrt()
        })
        .collect();
    assert!(max_abs_diff(&got, &want) < 1e-6, "{got:?} vs {want:?}");
    // Scale-invariant, and equal depths give ε/2 near and far alike (the paper's form gives
    // ε/(2d): near agreement costs more than far, which pushes near depths up hardest).
    let scaled = to_vec(depth_diff_local(a * 7.0, b * 7.0));
    assert!(max_abs_diff(&got, &scaled) < 1e-6);
    assert!((got[0] - got[3]).abs() < 1e-7);
    // No gradient where the depths agree: nothing pulls them apart or up.
    let z = tensor(vec![3.0; 4], [1, 1, 2, 2]).require_grad();
    let d = tensor(vec![3.0; 4], [1, 1, 2, 2]);
    let grads = depth_diff_local(z.clone(), d).sum().backward();
    let g = to_vec(z.grad(&grads).expect("gradient"));
    assert!(g.iter().all(|v| v.abs() < 1e-7), "{g:?}");
}

#[test]
fn the_scale_gauge_is_the_squared_mean_log_depth_and_pulls_the_scale_towards_one() {
    // Depths e^1 and e^2 on half the pixels each: mean ln ẑ = 1.5, the term 0.3 · 1.5².
    let (h, w) = (4, 6);
    let values: Vec<f32> = (0..h * w)
        .map(|i| if i % 2 == 0 { 1f32.exp() } else { 2f32.exp() })
        .collect();
    let depth = tensor(values, [1, 1, h, w]).require_grad();
    let mut x = static_inputs(h, w, 1.0);
    x.tgt_depth = vec![depth.clone(); 3];
    let gauge = |w: f64| {
        CbwLoss::with_options(
            LossWeights::from_row([0.0; 14]),
            LossConfig {
                scale_gauge: w,
                ..Default::default()
            },
        )
        .forward(&x)
        .breakdown
    };
    assert!(gauge(0.0).get(TermName::ScaleGauge).is_none(), "off at 0");
    let on = gauge(0.3);
    let v = scalar(on.get(TermName::ScaleGauge).expect("term").clone());
    assert!((v - 0.3 * 1.5 * 1.5).abs() < tol::LOSS_F32 * 10.0, "{v}");
    // Only the finest scale counts, and every depth is pushed down (the mean log depth is
    // above 0): d/dẑ = 2 w · 1.5 / (N ẑ).
    let g = to_vec(depth.grad(&on.total.backward()).expect("depth gradient"));
    for (i, gi) in g.iter().enumerate() {
        let z = if i % 2 == 0 { 1f64.exp() } else { 2f64.exp() };
        let expected = 2.0 * 0.3 * 1.5 / ((h * w) as f64 * z);
        assert!(
            (gi - expected).abs() < 1e-6,
            "pixel {i}: {gi} vs {expected}"
        );
    }
}

#[test]
fn the_outlier_mask_leaves_out_each_images_largest_errors_and_nothing_on_ties() {
    use cbwloss::losses::inlier_mask;
    // Two images of 20 distinct errors; 10 % is 2 pixels each.
    let values: Vec<f32> = (0..40).map(|i| ((i * 7) % 40) as f32).collect();
    let errors = tensor(values.clone(), [2, 1, 4, 5]);
    let keep = to_vec(inlier_mask(errors, 0.1));
    for img in 0..2 {
        let part = &values[img * 20..][..20];
        let mut sorted = part.to_vec();
        sorted.sort_by(f32::total_cmp);
        for (v, k) in part.iter().zip(&keep[img * 20..][..20]) {
            assert_eq!(*k == 1.0, *v < sorted[18], "image {img}, error {v}");
        }
    }
    // Equal errors: nothing is left out.
    let flat = to_vec(inlier_mask(tensor(vec![0.3; 40], [2, 1, 4, 5]), 0.1));
    assert!(flat.iter().all(|&k| k == 1.0));
}

#[test]
fn with_an_outlier_fraction_the_photometric_term_drops_the_worst_pixels() {
    // One reference matches the target except for an inverted patch (a "moving object"): left
    // out with 10 % of the pixels, most of its error no longer counts (SSIM's 3x3 window
    // spreads it a little wider than the patch).
    let (h, w) = (8, 10);
    let mut x = static_inputs(h, w, 4.0);
    let mut patched = to_vec(x.tgt_image.clone());
    for c in 0..3 {
        for (y, xx) in [(1, 1), (1, 2), (2, 1), (2, 2), (3, 3), (3, 4)] {
            patched[(c * h + y) * w + xx] = 1.0 - patched[(c * h + y) * w + xx];
        }
    }
    x.ref_images = vec![tensor(
        patched.into_iter().map(|v| v as f32).collect(),
        [1, 3, h, w],
    )];
    x.ref_depth = vec![x.ref_depth[0].clone()];
    x.tgt_to_ref.truncate(1);
    x.ref_to_tgt.truncate(1);
    let mut weights = LossWeights::from_row([0.0; 14]);
    weights.photo_tgt = 1.0;
    let photo = |fraction: f64| {
        let loss = CbwLoss::with_options(
            weights,
            LossConfig {
                photo_outlier_fraction: fraction,
                ..Default::default()
            },
        );
        term(&loss, &x, TermName::PhotoTgt)
    };
    let floor = (1.0 - SSIM_WEIGHT) * ERF_EPSILON;
    let (all, trimmed) = (photo(0.0), photo(0.1));
    assert!(
        all > floor + 1e-3,
        "the patch counts without the mask: {all}"
    );
    assert!(trimmed < all, "{trimmed} vs {all}");
}

/// Central differences of `f(a, b) = Σ weight · term(a, b)` in f64 against autodiff's
/// gradients w.r.t. both inputs (`[1, c, h, w]` each).
fn check_term_gradients(
    name: &str,
    (c, h, w): (usize, usize, usize),
    term: impl Fn(burn::tensor::Tensor<B, 4>, burn::tensor::Tensor<B, 4>) -> burn::tensor::Tensor<B, 1>,
) {
    let n = c * h * w;
    // Values apart (|a - b| > 0.05), so that no |·| sits at its kink.
    let a_v = pseudo_random(n, 21);
    let b_v: Vec<f64> = pseudo_random(n, 22)
        .iter()
        .zip(&a_v)
        .map(|(v, a)| if (v - a).abs() < 0.05 { v + 0.1 } else { *v })
        .collect();
    let f = |a: &[f64], b: &[f64]| -> f64 {
        to_vec(term(
            tensor_f64(a.to_vec(), [1, c, h, w]),
            tensor_f64(b.to_vec(), [1, c, h, w]),
        ))[0]
    };
    let a_t = tensor_f64(a_v.clone(), [1, c, h, w]).require_grad();
    let b_t = tensor_f64(b_v.clone(), [1, c, h, w]).require_grad();
    let grads = term(a_t.clone(), b_t.clone()).backward();
    let ga = to_vec(a_t.grad(&grads).expect("gradient of a"));
    let gb = to_vec(b_t.grad(&grads).expect("gradient of b"));
    let eps = 1e-6;
    for i in 0..n {
        for (which, g) in [("a", &ga), ("b", &gb)] {
            let (mut ap, mut am, mut bp, mut bm) =
                (a_v.clone(), a_v.clone(), b_v.clone(), b_v.clone());
            if which == "a" {
                ap[i] += eps;
                am[i] -= eps;
            } else {
                bp[i] += eps;
                bm[i] -= eps;
            }
            let fd = (f(&ap, &bp) - f(&am, &bm)) / (2.0 * eps);
            assert!(
                (fd - g[i]).abs() < tol::GRADIENT_F64,
                "{name}: d/d{which}[{i}]: fd {fd} vs autodiff {}",
                g[i]
            );
        }
    }
}

/// The composed reference paths of the photometric, feature and smoothness terms (which the
/// fused kernels are checked against in `kernels.rs`) have the gradients of their own
/// values: f64 central differences against autodiff.
#[test]
fn loss_term_references_match_finite_differences_in_f64() {
    use cbwloss::losses::{
        feature_perception::feature_error_reference, photometric::photometric_error_reference,
    };
    let weights = |n: usize| tensor_f64(pseudo_random(n, 23), [n]);
    check_term_gradients("feature", (4, 3, 5), |a, b| {
        (feature_error_reference(a, b).reshape([15]) * weights(15)).sum()
    });
    check_term_gradients("smoothness", (1, 5, 6), |x, img| {
        // The image is 3-channel; the second input's one channel is spread over three.
        let img = burn::tensor::Tensor::cat(vec![img.clone(), img.clone() * 0.5, img], 1);
        edge_aware_smoothness_reference(x, img).0
    });
    check_term_gradients("photometric", (3, 5, 6), |a, b| {
        (photometric_error_reference(a, b).reshape([30]) * weights(30)).sum()
    });
}
