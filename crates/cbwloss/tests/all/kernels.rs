//! The fused CPU kernels (`cbwloss::kernels`) against the composed reference paths: values and
//! gradients w.r.t. every input, on the training backend and on plain Flex. The references are
//! themselves checked against f64 finite differences in `geometry.rs` and `losses.rs` (f64
//! tensors always take the reference path).

use burn::tensor::Tensor;
use cbwloss::{
    geometry::{bilinear_sample, bilinear_sample_reference},
    losses::{
        feature_perception::{feature_error, feature_error_reference},
        photometric::{photometric_error, photometric_error_reference},
        smoothness::{edge_aware_smoothness, edge_aware_smoothness_reference},
    },
};

use crate::common::{pseudo_random, tensor, to_vec, tol, Inner, B};

/// max |a - b| / max(1, max |b|).
fn rel_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len(), "length mismatch");
    let scale = b.iter().fold(1e-12f64, |m, v| m.max(v.abs()));
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
        / scale
}

fn random(shape: [usize; 4], seed: u64, lo: f64, hi: f64) -> Tensor<B, 4> {
    let n = shape.iter().product();
    let v = pseudo_random(n, seed)
        .into_iter()
        .map(|x| (lo + (hi - lo) * x) as f32)
        .collect();
    tensor(v, shape)
}

/// Value and gradients of `Σ weights · f(x, y)` for a two-input op.
fn value_and_grads(
    f: impl Fn(Tensor<B, 4>, Tensor<B, 4>) -> Tensor<B, 4>,
    x: &Tensor<B, 4>,
    y: &Tensor<B, 4>,
    weight_seed: u64,
) -> ValueAndGrads {
    let (x, y) = (x.clone().require_grad(), y.clone().require_grad());
    let out = f(x.clone(), y.clone());
    let weights = random(out.dims(), weight_seed, -1.0, 1.0);
    let grads = (out.clone() * weights).sum().backward();
    let gx = x.grad(&grads).expect("gradient of the first input");
    let gy = y.grad(&grads).expect("gradient of the second input");
    (to_vec(out), to_vec(gx), to_vec(gy))
}

type ValueAndGrads = (Vec<f64>, Vec<f64>, Vec<f64>);

/// Asserts that the fused and reference value and gradients agree within the fused tolerance.
fn assert_same(case: &str, fused: &ValueAndGrads, reference: &ValueAndGrads, grads: [&str; 2]) {
    for (what, f, r) in [
        ("value", &fused.0, &reference.0),
        (grads[0], &fused.1, &reference.1),
        (grads[1], &fused.2, &reference.2),
    ] {
        let d = rel_diff(f, r);
        assert!(
            d < tol::FUSED_F32_REL,
            "{case} {what}: fused vs reference differ by {d:e} (relative)"
        );
    }
}

#[test]
fn fused_photometric_error_matches_the_composed_reference_in_value_and_gradients() {
    // Odd sizes, H = 2 and W = 2 (the smallest the reflection allows), 1 to 3 channels, similar and
    // dissimilar images (the clamp of the DSSIM is active on some pixels of the latter).
    let calls = cbwloss::kernels::fused_calls();
    for (shape, seed) in [
        ([2, 3, 5, 7], 1u64),
        ([1, 3, 2, 4], 2),
        ([2, 1, 6, 3], 3),
        ([2, 3, 16, 40], 4),
        ([1, 2, 3, 2], 5),
    ] {
        let a = random(shape, seed, 0.0, 1.0);
        let noise = random(shape, seed + 100, -0.1, 0.1);
        for b in [a.clone() + noise, random(shape, seed + 200, 0.0, 1.0)] {
            let fused = value_and_grads(photometric_error, &a, &b, seed + 300);
            let reference = value_and_grads(photometric_error_reference, &a, &b, seed + 300);
            assert_same(&format!("{shape:?}"), &fused, &reference, ["d/da", "d/db"]);
        }
    }
    assert!(
        cbwloss::kernels::fused_calls() >= calls + 8,
        "the fused path was not taken"
    );
}

#[test]
fn fused_smoothness_matches_the_composed_reference_in_value_and_gradients() {
    // One and several channels, the smallest size (2x2), a guide with other channel counts, and
    // quantised inputs whose neighbours tie (the sign of a zero difference is 0 on both paths).
    let as_4d = |v: Tensor<B, 1>| v.reshape([1, 1, 1, 1]);
    let calls = cbwloss::kernels::fused_calls();
    for (x_shape, guide_channels, seed) in [
        ([2, 1, 6, 9], 3, 41u64),
        ([1, 5, 4, 7], 3, 42),
        ([2, 3, 2, 2], 1, 43),
        ([1, 2, 8, 5], 2, 44),
    ] {
        let [n, _, h, w] = x_shape;
        let img = random([n, guide_channels, h, w], seed, 0.0, 1.0);
        let x = random(x_shape, seed + 1, 0.1, 4.0);
        let quantised = (x.clone() * 2.0).round() / 2.0;
        for x in [x, quantised] {
            let fused = value_and_grads(|a, b| as_4d(edge_aware_smoothness(a, b)), &x, &img, 0);
            let reference = value_and_grads(
                |a, b| as_4d(edge_aware_smoothness_reference(a, b).0),
                &x,
                &img,
                0,
            );
            assert_same(
                &format!("{x_shape:?}"),
                &fused,
                &reference,
                ["d/dx", "d/dimg"],
            );
        }
    }
    assert!(
        cbwloss::kernels::fused_calls() >= calls + 8,
        "the fused path was not taken"
    );
    // A guide that is data (the losses' frames) leaves the gradient of x as it is.
    let x = random([2, 4, 5, 6], 45, 0.0, 2.0);
    let img = random([2, 3, 5, 6], 46, 0.0, 1.0);
    let x_grad = |img: Tensor<B, 4>| {
        let x = x.clone().require_grad();
        let grads = edge_aware_smoothness(x.clone(), img).backward();
        to_vec(x.grad(&grads).expect("gradient of x"))
    };
    assert_eq!(x_grad(img.clone()), x_grad(img.require_grad()));
}

#[test]
fn fused_feature_error_matches_the_composed_reference_in_value_and_gradients() {
    // One and many channels, and quantised features that tie with their warped copy (the
    // sign of a zero difference is 0 on both paths).
    let calls = cbwloss::kernels::fused_calls();
    for (shape, seed) in [
        ([2, 1, 3, 4], 51u64),
        ([1, 9, 5, 6], 52),
        ([2, 64, 2, 3], 53),
    ] {
        let f = random(shape, seed, -1.0, 2.0);
        let warped = random(shape, seed + 1, -1.0, 2.0);
        let q = |t: Tensor<B, 4>| (t * 2.0).round() / 2.0;
        for (f, warped) in [(f.clone(), warped.clone()), (q(f), q(warped))] {
            let fused = value_and_grads(feature_error, &f, &warped, seed + 2);
            let reference = value_and_grads(feature_error_reference, &f, &warped, seed + 2);
            assert_same(
                &format!("{shape:?}"),
                &fused,
                &reference,
                ["d/df", "d/dwarped"],
            );
        }
    }
    assert!(
        cbwloss::kernels::fused_calls() >= calls + 6,
        "the fused path was not taken"
    );
}

#[test]
fn fused_bilinear_sampling_matches_the_composed_reference_in_value_and_gradients() {
    // Coordinates spread past every border (zero padding), 1 / 3 / 8 channels, output grids
    // smaller and larger than the image.
    for (img_shape, out_hw, seed) in [
        ([2, 3, 6, 9], [5, 7], 11u64),
        ([1, 1, 4, 4], [6, 6], 12),
        ([2, 8, 10, 12], [10, 12], 13),
    ] {
        let [n, _, h, w] = img_shape;
        let img = random(img_shape, seed, -1.0, 1.0);
        let count = n * out_hw[0] * out_hw[1];
        let r = pseudo_random(2 * count, seed + 1);
        let pix: Vec<f32> = r
            .chunks(2)
            .flat_map(|p| {
                [
                    (-1.5 + p[0] * (w as f64 + 2.0)) as f32,
                    (-1.5 + p[1] * (h as f64 + 2.0)) as f32,
                ]
            })
            .collect();
        let pix = tensor(pix, [n, out_hw[0], out_hw[1], 2]);
        let calls = cbwloss::kernels::fused_calls();
        let fused = value_and_grads(bilinear_sample, &img, &pix, seed + 2);
        assert!(
            cbwloss::kernels::fused_calls() > calls,
            "the fused path was not taken"
        );
        let reference = value_and_grads(bilinear_sample_reference, &img, &pix, seed + 2);
        let case = format!("{img_shape:?}");
        assert_same(&case, &fused, &reference, ["d/dimg", "d/dpix"]);
        assert!(
            fused.0.contains(&0.0),
            "some samples fall outside the image and must be zero"
        );
    }
}

#[test]
fn fused_sampling_reads_coordinates_in_the_projections_permuted_layout() {
    // A projection hands its coordinates over as `[B, 2, H, W]` planes permuted to
    // `[B, H, W, 2]`; the fused kernel reads that view in place (no copy), with 2 channels
    // (per-pixel taps) and 12 (the tap table), one NaN coordinate that must sample 0.
    for (c, seed) in [(2usize, 31u64), (12, 32)] {
        let (n, h, w, ho, wo) = (2, 7, 9, 6, 8);
        let img = random([n, c, h, w], seed, -1.0, 1.0);
        let mut planes: Vec<f32> = pseudo_random(n * 2 * ho * wo, seed + 1)
            .into_iter()
            .enumerate()
            .map(|(k, v)| {
                let extent = if (k / (ho * wo)) % 2 == 0 { w } else { h };
                (-1.5 + v * (extent as f64 + 2.0)) as f32
            })
            .collect();
        planes[5] = f32::NAN;
        let pix = tensor(planes, [n, 2, ho, wo]).permute([0, 2, 3, 1]);
        let contiguous = tensor(
            to_vec(pix.clone()).iter().map(|&v| v as f32).collect(),
            [n, ho, wo, 2],
        );
        let fused = value_and_grads(bilinear_sample, &img, &pix, seed + 2);
        let reference = value_and_grads(bilinear_sample, &img, &contiguous, seed + 2);
        assert_eq!(
            fused, reference,
            "{c} channels: the permuted view must sample exactly as its contiguous copy"
        );
        let nan_pixel = 5; // image 0, plane x, pixel 5
        for ch in 0..c {
            assert_eq!(
                fused.0[ch * ho * wo + nan_pixel],
                0.0,
                "a NaN coordinate samples 0"
            );
        }
        let valid: Vec<f32> = to_vec(contiguous.clone())
            .iter()
            .map(|&v| if v.is_nan() { 0.0 } else { v as f32 })
            .collect();
        let valid = tensor(valid, [n, ho, wo, 2]);
        let fused = value_and_grads(bilinear_sample, &img, &valid, seed + 2);
        let composed = value_and_grads(bilinear_sample_reference, &img, &valid, seed + 2);
        assert_same(
            &format!("{c} channels"),
            &fused,
            &composed,
            ["d/dimg", "d/dpix"],
        );
    }
}

#[test]
fn fused_kernels_on_plain_flex_match_the_reference() {
    let dev = Default::default();
    let to_inner = |t: Tensor<B, 4>| Tensor::<Inner, 4>::from_data(t.into_data(), &dev);
    let a = random([2, 3, 8, 10], 21, 0.0, 1.0);
    let b = random([2, 3, 8, 10], 22, 0.0, 1.0);
    let d = rel_diff(
        &to_vec(photometric_error(to_inner(a.clone()), to_inner(b.clone()))),
        &to_vec(photometric_error_reference(
            to_inner(a.clone()),
            to_inner(b),
        )),
    );
    assert!(d < tol::FUSED_F32_REL, "photometric on Flex: {d:e}");
    let pix = random([2, 8, 10, 2], 23, -1.0, 10.0);
    let d = rel_diff(
        &to_vec(bilinear_sample(to_inner(a.clone()), to_inner(pix.clone()))),
        &to_vec(bilinear_sample_reference(
            to_inner(a.clone()),
            to_inner(pix),
        )),
    );
    assert!(d < tol::FUSED_F32_REL, "sampling on Flex: {d:e}");
    let x = random([2, 2, 8, 10], 24, 0.0, 3.0);
    let d = rel_diff(
        &to_vec(edge_aware_smoothness(
            to_inner(x.clone()),
            to_inner(a.clone()),
        )),
        &to_vec(edge_aware_smoothness_reference(to_inner(x), to_inner(a)).0),
    );
    assert!(d < tol::FUSED_F32_REL, "smoothness on Flex: {d:e}");
}

#[test]
fn fused_kernels_with_a_detached_input_give_the_same_gradient_to_the_other() {
    // The warp's usual case: the sampled frame (and the photometric error's target) is data and
    // takes no gradient, so the kernels skip it; the other input's gradient must not change.
    // Sampling with 3 channels (one tap per pixel) and 12 (the tap table).
    for (shape, seed) in [([1, 3, 5, 6], 31u64), ([2, 12, 5, 6], 33)] {
        let img = random(shape, seed, 0.0, 1.0);
        let pix = random([shape[0], 4, 4, 2], seed + 1, -0.8, 6.3);
        let weights = random([shape[0], shape[1], 4, 4], seed + 2, -1.0, 1.0);
        let coordinate_grad = |img: Tensor<B, 4>| {
            let pix = pix.clone().require_grad();
            let grads = (bilinear_sample(img, pix.clone()) * weights.clone())
                .sum()
                .backward();
            to_vec(pix.grad(&grads).expect("coordinate gradient"))
        };
        let detached = coordinate_grad(img.clone());
        let tracked = coordinate_grad(img.clone().require_grad());
        assert!(detached.iter().any(|v| v.abs() > 1e-3), "{detached:?}");
        assert_eq!(
            detached, tracked,
            "{shape:?}: sampling's coordinate gradient"
        );
        let reference = {
            let pix = pix.clone().require_grad();
            let grads = (bilinear_sample_reference(img.clone(), pix.clone()) * weights.clone())
                .sum()
                .backward();
            to_vec(pix.grad(&grads).expect("coordinate gradient"))
        };
        let d = rel_diff(&detached, &reference);
        assert!(
            d < tol::FUSED_F32_REL,
            "{shape:?}: against the reference {d:e}"
        );
    }
    let a = random([2, 3, 6, 7], 35, 0.0, 1.0);
    let b = random([2, 3, 6, 7], 36, 0.0, 1.0);
    let weights = random([2, 1, 6, 7], 37, -1.0, 1.0);
    let warped_grad = |a: Tensor<B, 4>| {
        let b = b.clone().require_grad();
        let grads = (photometric_error(a, b.clone()) * weights.clone())
            .sum()
            .backward();
        to_vec(b.grad(&grads).expect("gradient of the warped frame"))
    };
    assert_eq!(
        warped_grad(a.clone()),
        warped_grad(a.clone().require_grad()),
        "photometric error's gradient of the warped frame"
    );
}

/// Redraws every randomly initialised parameter of a module (one whose values are not all
/// equal, or a single value: the disparity heads' biases) from [`pseudo_random`], so that the model does not depend on what other tests draw
/// from the backend's global RNG meanwhile (`CbwModel::init_seeded` orders only seeded inits):
/// weights uniform in ±sqrt(6 / fan_in) (He), vectors (biases) in ±0.05. Constant parameters
/// (BatchNorm's γ = 1, β = 0, zero-initialised biases) stay as they are.
struct Redraw {
    next: u64,
}

impl burn::module::ModuleMapper<B> for Redraw {
    fn map_float<const D: usize>(
        &mut self,
        param: burn::module::Param<Tensor<B, D>>,
    ) -> burn::module::Param<Tensor<B, D>> {
        let (id, tensor, mapper) = param.consume();
        let dims = tensor.dims();
        let values = to_vec(tensor.clone());
        if values.len() > 1 && values.iter().all(|&v| v == values[0]) {
            return burn::module::Param::from_mapped_value(id, tensor, mapper);
        }
        let bound = match D {
            4 => (6.0 / (dims[1] * dims[2] * dims[3]) as f64).sqrt(),
            2 => (6.0 / dims[0] as f64).sqrt(),
            _ => 0.05,
        };
        self.next += 1;
        let drawn: Vec<f32> = pseudo_random(values.len(), 7000 + self.next)
            .into_iter()
            .map(|u| (bound * (2.0 * u - 1.0)) as f32)
            .collect();
        let fresh =
            Tensor::<B, D>::from_data(burn::tensor::TensorData::new(drawn, dims), &tensor.device())
                .set_require_grad(tensor.is_require_grad());
        burn::module::Param::from_mapped_value(id, fresh, mapper)
    }
}

#[test]
fn a_training_step_is_deterministic_and_the_same_with_and_without_the_fused_kernels() {
    use burn::module::{Module, ModuleVisitor, Param};
    use burn::optim::GradientsParams;
    use cbwloss::{
        bench::synthetic_batch,
        config::Config,
        kernels::with_fused,
        train::{forward_loss, CbwModel},
    };

    struct Collect<'a> {
        grads: &'a GradientsParams,
        path: Vec<String>,
        out: Vec<(String, Vec<f64>)>,
    }
    impl ModuleVisitor<B> for Collect<'_> {
        fn enter_module(&mut self, name: &str, _container: &str) {
            self.path.push(name.to_string());
        }
        fn exit_module(&mut self, _name: &str, _container: &str) {
            self.path.pop();
        }
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<B, D>>) {
            if let Some(g) = self.grads.get::<Inner, D>(param.id) {
                self.out.push((self.path.join("."), to_vec(g)));
            }
        }
    }

    let mut config = Config::default();
    config.data.height = 64;
    config.data.width = 128;
    config.train.batch_size = 2;
    let config = config.resolve().expect("valid config");
    let device = Default::default();
    let model = CbwModel::<B>::init(&config, &device).map(&mut Redraw { next: 0 });
    let batch = synthetic_batch(&config, 3).to_device::<B>(&device);
    // The same batch with every pixel moved by one f32 ulp: how far f32 rounding alone moves
    // a step's gradients (the rounding floor the fused kernels are held to).
    let mut nudged_host = synthetic_batch(&config, 3);
    for frame in &mut nudged_host.frames {
        for (i, v) in frame.iter_mut().enumerate() {
            let bits = v.to_bits();
            *v = f32::from_bits(if i % 2 == 0 {
                bits + 1
            } else {
                bits.saturating_sub(1)
            });
        }
    }
    let nudged = nudged_host.to_device::<B>(&device);
    let loss = config.loss.build();
    let run = |on: bool, batch: &cbwloss::data::batch::DeviceBatch<B>| {
        with_fused(on, || {
            let calls = cbwloss::kernels::fused_calls();
            let pass = forward_loss(&model, batch, &loss, config.model.inverse_pose);
            assert_eq!(cbwloss::kernels::fused_calls() > calls, on, "dispatch");
            let total = to_vec(pass.loss.breakdown.total.clone())[0];
            let grads = GradientsParams::from_grads(pass.loss.breakdown.total.backward(), &model);
            let mut c = Collect {
                grads: &grads,
                path: Vec::new(),
                out: Vec::new(),
            };
            model.visit(&mut c);
            (total, c.out)
        })
    };
    let (fused_total, fused_grads) = run(true, &batch);
    let (ref_total, ref_grads) = run(false, &batch);
    let (_, floor_grads) = run(false, &nudged);
    // Deterministic: the same step again gives bit-identical gradients (the resume test and
    // reproducible runs rely on it; the convolution weight gradient's parallel sum used to
    // change its order from run to run).
    let (again_total, again_grads) = run(true, &batch);
    assert_eq!(again_total, fused_total);
    let differ: Vec<&str> = fused_grads
        .iter()
        .zip(&again_grads)
        .filter(|(a, b)| a.1 != b.1)
        .map(|(a, _)| a.0.as_str())
        .collect();
    assert!(
        differ.is_empty(),
        "run twice, the gradients of {differ:?} differ"
    );
    let d = (fused_total - ref_total).abs() / ref_total.abs();
    assert!(d < tol::FUSED_F32_REL, "loss {fused_total} vs {ref_total}");
    assert_eq!(fused_grads.len(), ref_grads.len());
    assert!(fused_grads.len() > 50, "every parameter has a gradient");
    // Each parameter's gradient moves no further with the fused kernels than f32 rounding
    // moves it (measured 2026-12-17 with the padding and batch-norm kernels wired: at most
    // 1.11x the one-ulp floor, on CameraNet's first bias; the largest difference, 2.5e-3 of the
    // full-resolution disparity head's bias gradient, a sum of cancelling terms, is its floor).
    let over: Vec<String> = fused_grads
        .iter()
        .zip(ref_grads.iter().zip(&floor_grads))
        .filter_map(|((p, f), ((_, r), (_, n)))| {
            let (moved, floor) = (rel_diff(f, r), rel_diff(n, r).max(tol::FUSED_F32_REL));
            (moved > tol::ROUNDING_FLOOR_FACTOR * floor)
                .then(|| format!("{p}: {moved:e} (one-ulp floor {floor:e})"))
        })
        .collect();
    assert!(
        over.is_empty(),
        "the fused kernels move these gradients beyond f32 rounding: {over:#?}"
    );
}

#[test]
fn fused_adamw_matches_burns_adamw_over_several_steps() {
    use burn::optim::{AdamWState, SimpleOptimizer};
    use cbwloss::kernels::adamw::FusedAdamW;

    let fused = FusedAdamW::new(0.9, 0.999, 1e-7, 0.01);
    let reference = fused.reference();
    let dev = Default::default();
    let inner = |t: Tensor<B, 4>| Tensor::<Inner, 4>::from_data(t.into_data(), &dev);
    let shape = [3, 4, 5, 70_000 / 60]; // more than one parallel chunk
    let mut p_f = inner(random(shape, 41, -1.0, 1.0));
    let mut p_r = p_f.clone();
    let (mut s_f, mut s_r): (Option<AdamWState<Inner, 4>>, Option<AdamWState<Inner, 4>>) =
        (None, None);
    let calls = cbwloss::kernels::fused_calls();
    for step in 0..4u64 {
        let g = inner(random(shape, 50 + step, -0.5, 0.5));
        let lr = 1e-3 * (step + 1) as f64;
        let (p, s) = fused.step(lr, p_f, g.clone(), s_f);
        (p_f, s_f) = (p, s);
        let (p, s) = reference.step(lr, p_r, g, s_r);
        (p_r, s_r) = (p, s);
        let d = rel_diff(&to_vec(p_f.clone()), &to_vec(p_r.clone()));
        assert!(
            d < tol::FUSED_F32_REL,
            "step {step}: parameters differ by {d:e}"
        );
        let (mf, mr) = (s_f.as_ref().expect("state"), s_r.as_ref().expect("state"));
        assert_eq!(mf.momentum.time, mr.momentum.time);
        for (what, a, b) in [
            ("m", &mf.momentum.moment_1, &mr.momentum.moment_1),
            ("v", &mf.momentum.moment_2, &mr.momentum.moment_2),
        ] {
            let d = rel_diff(&to_vec(a.clone()), &to_vec(b.clone()));
            assert!(
                d < tol::FUSED_F32_REL,
                "step {step}: {what} differs by {d:e}"
            );
        }
    }
    assert!(
        cbwloss::kernels::fused_calls() >= calls + 4,
        "the fused path was not taken"
    );
}

#[test]
fn fused_elu_matches_the_composed_reference_in_value_and_gradient() {
    use cbwloss::models::{elu, elu_reference};
    // Values on both sides of 0 and exactly 0 (its gradient is 1 on both paths), large
    // inputs (finite gradient 1, where burn's own elu gives NaN), ranks 4 and 2.
    let mut v: Vec<f32> = pseudo_random(2 * 3 * 5 * 7, 61)
        .into_iter()
        .map(|u| (8.0 * u - 4.0) as f32)
        .collect();
    v[..4].copy_from_slice(&[0.0, 100.0, -100.0, -1e-8]);
    let run = |f: &dyn Fn(Tensor<B, 4>) -> Tensor<B, 4>| {
        let x = tensor(v.clone(), [2, 3, 5, 7]).require_grad();
        let out = f(x.clone());
        let weights = random(out.dims(), 62, -1.0, 1.0);
        let grads = (out.clone() * weights).sum().backward();
        (to_vec(out), to_vec(x.grad(&grads).expect("input gradient")))
    };
    let calls = cbwloss::kernels::fused_calls();
    // On a tensor the caller keeps (computed on a copy) and on an op's fresh output (`x * 1`,
    // held by nobody else: computed in its own buffer).
    let fused = run(&|x| elu(x));
    let fused_fresh = run(&|x| elu(x * 1.0));
    assert!(
        cbwloss::kernels::fused_calls() > calls,
        "the fused path was not taken"
    );
    let reference = run(&|x| elu_reference(x));
    assert!(fused.1.iter().all(|g| g.is_finite()), "{:?}", fused.1);
    for (what, f, r) in [
        ("value", &fused.0, &reference.0),
        ("gradient", &fused.1, &reference.1),
        ("value, fresh input", &fused_fresh.0, &reference.0),
        ("gradient, fresh input", &fused_fresh.1, &reference.1),
    ] {
        let d = rel_diff(f, r);
        assert!(d < tol::FUSED_F32_REL, "elu {what}: {d:e}");
    }
    assert_eq!(fused.0, fused_fresh.0, "in place and on a copy differ");
    let x2 = tensor(v[..10].to_vec(), [2, 5]).require_grad();
    let grads = elu(x2.clone()).sum().backward();
    let g = to_vec(x2.grad(&grads).expect("gradient"));
    assert_eq!(g[0], 1.0, "d/dx at 0");
    assert_eq!(g[1], 1.0, "d/dx at 100");
    // Plain Flex (inference).
    let dev = Default::default();
    let inner = Tensor::<Inner, 4>::from_data(tensor(v.clone(), [2, 3, 5, 7]).into_data(), &dev);
    let before = to_vec(inner.clone());
    let on_copy = to_vec(elu(inner.clone()));
    assert_eq!(
        to_vec(inner.clone()),
        before,
        "elu changed a tensor its caller keeps"
    );
    let in_place = to_vec(elu(inner.clone() * 1.0));
    assert_eq!(on_copy, in_place, "elu in place and on a copy differ");
    let d = rel_diff(&on_copy, &to_vec(elu_reference(inner)));
    assert!(d < tol::FUSED_F32_REL, "elu on Flex: {d:e}");
    // The negative side's exponential (a polynomial, not the library's) against f64 on a
    // dense grid of [-90, 0], values and gradients: within a few f32 ulp of values in (-1, 0].
    let n = 20_001;
    let grid: Vec<f32> = (0..n).map(|i| -90.0 * i as f32 / (n - 1) as f32).collect();
    let x = tensor(grid.clone(), [1, 1, 1, n]).require_grad();
    let y = elu(x.clone());
    let grads = y.clone().sum().backward();
    let (y, g) = (to_vec(y), to_vec(x.grad(&grads).expect("gradient")));
    for (i, &xi) in grid.iter().enumerate() {
        let e = (xi as f64).exp();
        assert!(
            (y[i] - (e - 1.0)).abs() < 3e-7,
            "elu({xi}) = {} vs {}",
            y[i],
            e - 1.0
        );
        assert!((g[i] - e).abs() < 3e-7, "elu'({xi}) = {} vs {e}", g[i]);
    }
}

#[test]
fn fused_reflection_padding_matches_the_composed_reference_in_value_and_gradient() {
    use cbwloss::kernels::pad::{reflection_pad1, reflection_pad1_reference};
    // The smallest side the reflection allows (2), odd sizes, one and many channels.
    for (shape, seed) in [
        ([2, 3, 2, 2], 41u64),
        ([1, 1, 5, 7], 42),
        ([2, 16, 6, 9], 43),
        ([1, 2, 3, 2], 44),
    ] {
        let run = |f: &dyn Fn(Tensor<B, 4>) -> Tensor<B, 4>| {
            let x = random(shape, seed, -1.0, 1.0).require_grad();
            let out = f(x.clone());
            let weights = random(out.dims(), seed + 1, -1.0, 1.0);
            let grads = (out.clone() * weights).sum().backward();
            (to_vec(out), to_vec(x.grad(&grads).expect("input gradient")))
        };
        let calls = cbwloss::kernels::fused_calls();
        let fused = run(&reflection_pad1);
        assert!(
            cbwloss::kernels::fused_calls() > calls,
            "the fused path was not taken"
        );
        let reference = run(&reflection_pad1_reference);
        for (what, f, r) in [
            ("value", &fused.0, &reference.0),
            ("gradient", &fused.1, &reference.1),
        ] {
            let d = rel_diff(f, r);
            assert!(d < tol::FUSED_F32_REL, "{shape:?} {what}: {d:e}");
        }
    }
    // Plain Flex (validation, inference).
    let dev = Default::default();
    let x = random([1, 3, 4, 5], 45, 0.0, 1.0);
    let inner = Tensor::<Inner, 4>::from_data(x.clone().into_data(), &dev);
    let d = rel_diff(
        &to_vec(reflection_pad1(inner.clone())),
        &to_vec(reflection_pad1_reference(inner)),
    );
    assert!(d < tol::FUSED_F32_REL, "padding on Flex: {d:e}");
}

/// A BatchNorm of `c` channels with γ, β and running statistics away from their 1 / 0
/// defaults (from `seed`).
fn batch_norm_away_from_defaults(c: usize, seed: u64) -> burn::nn::BatchNorm<B> {
    use burn::module::Param;
    let dev = Default::default();
    let mut bn = burn::nn::BatchNormConfig::new(c).init(&dev);
    let vec1 = |seed: u64, lo: f64, hi: f64| {
        let v: Vec<f32> = pseudo_random(c, seed)
            .into_iter()
            .map(|x| (lo + (hi - lo) * x) as f32)
            .collect();
        Tensor::<B, 1>::from_data(burn::tensor::TensorData::new(v, [c]), &dev)
    };
    bn.gamma = Param::from_tensor(vec1(seed + 1, 0.5, 1.5));
    bn.beta = Param::from_tensor(vec1(seed + 2, -0.5, 0.5));
    bn.running_mean = burn::module::RunningState::new(vec1(seed + 3, -0.2, 0.2));
    bn.running_var = burn::module::RunningState::new(vec1(seed + 4, 0.5, 2.0));
    bn
}

#[test]
fn fused_batch_norm_and_batch_norm_relu_match_burns_modules_in_value_gradients_and_running_statistics(
) {
    use cbwloss::kernels::{
        batch_norm::{batch_norm, batch_norm_relu},
        with_fused,
    };
    let dev = Default::default();
    let bn_fn = |relu: bool| {
        if relu {
            batch_norm_relu::<B>
        } else {
            batch_norm::<B>
        }
    };
    for ((shape, seed), relu) in [
        ([2, 3, 4, 5], 51u64),
        ([1, 8, 3, 3], 52),
        ([3, 2, 1, 1], 53),
    ]
    .into_iter()
    .flat_map(|case| [(case, false), (case, true)])
    {
        let c = shape[1];
        let init = || batch_norm_away_from_defaults(c, seed);
        let run = |fused: bool| {
            with_fused(fused, || {
                let bn = init();
                let x = (random(shape, seed, -2.0, 3.0) * 1.5).require_grad();
                let out = bn_fn(relu)(&bn, x.clone());
                let weights = random(out.dims(), seed + 5, -1.0, 1.0);
                let grads = (out.clone() * weights).sum().backward();
                (
                    to_vec(out),
                    to_vec(x.grad(&grads).expect("dx")),
                    to_vec(bn.gamma.grad(&grads).expect("dgamma")),
                    to_vec(bn.beta.grad(&grads).expect("dbeta")),
                    to_vec(bn.running_mean.value()),
                    to_vec(bn.running_var.value()),
                )
            })
        };
        let calls = cbwloss::kernels::fused_calls();
        let fused = run(true);
        assert!(
            cbwloss::kernels::fused_calls() > calls,
            "the fused path was not taken"
        );
        let reference = run(false);
        for (what, f, r) in [
            ("value", &fused.0, &reference.0),
            ("d/dx", &fused.1, &reference.1),
            ("d/dgamma", &fused.2, &reference.2),
            ("d/dbeta", &fused.3, &reference.3),
            ("running mean", &fused.4, &reference.4),
            ("running var", &fused.5, &reference.5),
        ] {
            let d = rel_diff(f, r);
            assert!(
                d < tol::FUSED_F32_REL,
                "{shape:?} relu {relu} {what}: {d:e}"
            );
        }
        // Inference on plain Flex: the running statistics, one affine pass, on a tensor the
        // caller keeps (a copy) and on a fresh one (`x * 1`, in its own buffer).
        let bn = burn::module::AutodiffModule::valid(&init());
        let x = Tensor::<Inner, 4>::from_data(random(shape, seed + 6, -1.0, 1.0).into_data(), &dev);
        let before = to_vec(x.clone());
        let infer = |on: bool, fresh: bool| {
            with_fused(on, || {
                let x = if fresh { x.clone() * 1.0 } else { x.clone() };
                to_vec(if relu {
                    batch_norm_relu(&bn, x)
                } else {
                    batch_norm(&bn, x)
                })
            })
        };
        let (fused, reference) = (infer(true, false), infer(false, false));
        assert_eq!(
            to_vec(x.clone()),
            before,
            "{shape:?}: batch norm changed its input"
        );
        assert_eq!(
            fused,
            infer(true, true),
            "{shape:?}: in place and on a copy differ"
        );
        let d = rel_diff(&fused, &reference);
        assert!(
            d < tol::FUSED_F32_REL,
            "{shape:?} relu {relu} inference: {d:e}"
        );
        if relu {
            assert!(fused.iter().all(|&v| v >= 0.0), "relu output {fused:?}");
        }
    }
}

/// The decoder's skip join `reflection_pad1(cat([upsample2(x), skip], 1))`, with and without
/// a skip, at odd and tiny sizes: the fused op against burn's composed ops within the fused
/// tolerance in value and both inputs' gradients, and bitwise equal, value and gradients, to
/// the path it replaced (burn's upsampling and concatenation, then the fused padding), so the
/// training trajectories do not move; on plain Flex too.
#[test]
fn fused_upsample_cat_pad_matches_the_composed_join_in_value_and_both_gradients() {
    use burn::tensor::module::interpolate;
    use burn::tensor::ops::{InterpolateMode, InterpolateOptions};
    use cbwloss::kernels::{
        pad::reflection_pad1,
        upsample::{upsample_cat_pad, upsample_cat_pad_reference},
    };
    let replaced = |x: Tensor<B, 4>, skip: Option<Tensor<B, 4>>| {
        let [_, _, h, w] = x.dims();
        let up = interpolate(
            x,
            [2 * h, 2 * w],
            InterpolateOptions::new(InterpolateMode::Nearest),
        );
        reflection_pad1(match skip {
            Some(s) => Tensor::cat(vec![up, s], 1),
            None => up,
        })
    };
    type Join<'a> = dyn Fn(Tensor<B, 4>, Option<Tensor<B, 4>>) -> Tensor<B, 4> + 'a;
    for ([n, cx, h, w], cs, seed) in [
        ([2, 3, 2, 3], 2usize, 81u64),
        ([1, 2, 1, 1], 3, 82),
        ([1, 4, 3, 5], 0, 83),
        ([2, 1, 4, 2], 5, 84),
    ] {
        let run = |join: &Join<'_>| {
            let x = random([n, cx, h, w], seed, -1.0, 1.0).require_grad();
            let skip =
                (cs > 0).then(|| random([n, cs, 2 * h, 2 * w], seed + 1, -1.0, 1.0).require_grad());
            let out = join(x.clone(), skip.clone());
            assert_eq!(out.dims(), [n, cx + cs, 2 * h + 2, 2 * w + 2]);
            let weights = random(out.dims(), seed + 2, -1.0, 1.0);
            let grads = (out.clone() * weights).sum().backward();
            (
                to_vec(out),
                to_vec(x.grad(&grads).expect("dx")),
                skip.map(|s| to_vec(s.grad(&grads).expect("d skip"))),
            )
        };
        let calls = cbwloss::kernels::fused_calls();
        let fused = run(&|x, s| upsample_cat_pad(x, s));
        assert!(
            cbwloss::kernels::fused_calls() > calls,
            "the fused path was not taken"
        );
        let reference =
            cbwloss::kernels::with_fused(false, || run(&|x, s| upsample_cat_pad_reference(x, s)));
        let before = run(&|x, s| replaced(x, s));
        let case = ([n, cx, h, w], cs);
        for (what, f, r) in [
            ("value", &fused.0, &reference.0),
            ("dx", &fused.1, &reference.1),
        ] {
            let d = rel_diff(f, r);
            assert!(d < tol::FUSED_F32_REL, "{case:?} {what}: {d:e}");
        }
        if let (Some(f), Some(r)) = (&fused.2, &reference.2) {
            let d = rel_diff(f, r);
            assert!(d < tol::FUSED_F32_REL, "{case:?} d skip: {d:e}");
        }
        assert_eq!(fused, before, "{case:?}: not bitwise the path it replaced");
        // Plain Flex (inference).
        let dev = Default::default();
        let inner = |t: Tensor<B, 4>| Tensor::<Inner, 4>::from_data(t.into_data(), &dev);
        let x = inner(random([n, cx, h, w], seed + 3, -1.0, 1.0));
        let skip = (cs > 0).then(|| inner(random([n, cs, 2 * h, 2 * w], seed + 4, -1.0, 1.0)));
        let got = to_vec(upsample_cat_pad(x.clone(), skip.clone()));
        let want =
            cbwloss::kernels::with_fused(false, || to_vec(upsample_cat_pad_reference(x, skip)));
        assert_eq!(got, want, "{case:?} on Flex: a copy must be exact");
    }
}

/// The end of a ResNet block, `relu(bn(x) + residual)`: on the training backend the composed
/// form (fused batch norm, then burn's add and ReLU) in value and every input's gradient against
/// burn's modules; at inference (plain Flex) one pass, bitwise equal to the composed form of
/// the fused batch norm, within the fused tolerance of burn's modules, in place on a fresh
/// input and on a copy of one its caller keeps (which keeps its values).
#[test]
fn fused_batch_norm_add_relu_matches_the_composed_block_end_in_value_and_every_gradient() {
    use burn::tensor::activation::relu;
    use cbwloss::kernels::{
        batch_norm::{batch_norm, batch_norm_add_relu},
        with_fused,
    };
    let dev = Default::default();
    for (shape, seed) in [
        ([2, 3, 4, 5], 71u64),
        ([1, 8, 3, 3], 72),
        ([3, 2, 1, 1], 73),
    ] {
        let c = shape[1];
        let init = || batch_norm_away_from_defaults(c, seed);
        let run = |fused: bool| {
            with_fused(fused, || {
                let bn = init();
                let x = random(shape, seed, -2.0, 3.0).require_grad();
                let r = random(shape, seed + 5, -1.0, 1.0).require_grad();
                let out = if fused {
                    batch_norm_add_relu(&bn, x.clone(), r.clone())
                } else {
                    relu(bn.forward(x.clone()) + r.clone())
                };
                let weights = random(out.dims(), seed + 6, -1.0, 1.0);
                let grads = (out.clone() * weights).sum().backward();
                [
                    to_vec(out),
                    to_vec(x.grad(&grads).expect("dx")),
                    to_vec(r.grad(&grads).expect("d residual")),
                    to_vec(bn.gamma.grad(&grads).expect("dgamma")),
                    to_vec(bn.beta.grad(&grads).expect("dbeta")),
                    to_vec(bn.running_mean.value()),
                    to_vec(bn.running_var.value()),
                ]
            })
        };
        let (fused, reference) = (run(true), run(false));
        for (what, f, r) in [
            "value",
            "d/dx",
            "d/d residual",
            "d/dgamma",
            "d/dbeta",
            "running mean",
            "running var",
        ]
        .iter()
        .zip(&fused)
        .zip(&reference)
        .map(|((w, f), r)| (w, f, r))
        {
            let d = rel_diff(f, r);
            assert!(d < tol::FUSED_F32_REL, "{shape:?} training {what}: {d:e}");
        }
        // Inference.
        let bn = burn::module::AutodiffModule::valid(&init());
        let inner = |t: Tensor<B, 4>| Tensor::<Inner, 4>::from_data(t.into_data(), &dev);
        let x = inner(random(shape, seed + 7, -2.0, 2.0));
        let r = inner(random(shape, seed + 8, -1.0, 1.0));
        let (x_before, r_before) = (to_vec(x.clone()), to_vec(r.clone()));
        let calls = cbwloss::kernels::fused_calls();
        let on_copy = to_vec(batch_norm_add_relu(&bn, x.clone(), r.clone()));
        assert!(
            cbwloss::kernels::fused_calls() > calls,
            "the fused path was not taken"
        );
        assert_eq!(to_vec(x.clone()), x_before, "{shape:?}: the input changed");
        assert_eq!(
            to_vec(r.clone()),
            r_before,
            "{shape:?}: the residual changed"
        );
        let in_place = to_vec(batch_norm_add_relu(&bn, x.clone() * 1.0, r.clone()));
        assert_eq!(
            on_copy, in_place,
            "{shape:?}: in place and on a copy differ"
        );
        let composed = to_vec(relu(batch_norm(&bn, x.clone()) + r.clone()));
        assert_eq!(
            on_copy, composed,
            "{shape:?}: not bitwise the composed form"
        );
        let modules = with_fused(false, || to_vec(relu(bn.forward(x.clone()) + r.clone())));
        let d = rel_diff(&on_copy, &modules);
        assert!(d < tol::FUSED_F32_REL, "{shape:?} inference: {d:e}");
        assert!(on_copy.iter().all(|&v| v >= 0.0), "relu output {on_copy:?}");
    }
}

/// Value and gradients (w.r.t. the depth and the pose) of the camera-flow warp on one path:
/// every result's values, then `Σ w·pixels + Σ w·flow + Σ w·computed depth` differentiated.
fn warp_value_and_grads(
    warp: impl Fn(Tensor<B, 4>, Tensor<B, 3>, Tensor<B, 3>, Tensor<B, 3>) -> cbwloss::geometry::Warp<B>,
    depth: &Tensor<B, 4>,
    pose: &Tensor<B, 3>,
    (k, k_inv): (&Tensor<B, 3>, &Tensor<B, 3>),
    seed: u64,
) -> [Vec<f64>; 6] {
    let (depth, pose) = (depth.clone().require_grad(), pose.clone().require_grad());
    let w = warp(depth.clone(), k.clone(), k_inv.clone(), pose.clone());
    let weighted = |t: Tensor<B, 4>, s: u64| {
        let weights = random(t.dims(), s, -1.0, 1.0);
        (t * weights).sum()
    };
    let total = weighted(w.pixels.clone(), seed)
        + weighted(w.flow.clone(), seed + 1)
        + weighted(w.computed_depth.clone(), seed + 2);
    let grads = total.backward();
    let gd = depth.grad(&grads).expect("gradient of the depth");
    let gp = pose.grad(&grads).expect("gradient of the pose");
    [
        to_vec(w.pixels),
        to_vec(w.flow),
        to_vec(w.computed_depth),
        to_vec(w.valid),
        to_vec(gd),
        to_vec(gp),
    ]
}

#[test]
fn fused_camera_flow_warp_matches_the_composed_reference_in_every_result_and_gradient() {
    use cbwloss::geometry::{
        camera_flow_warp, camera_flow_warp_reference, pose_vec_to_mat, Intrinsics,
    };
    // Small and odd sizes; poses from a small motion (most pixels in view) to a large one that
    // puts some points outside the image and some behind the camera (the clamp of z active).
    let calls = cbwloss::kernels::fused_calls();
    for (b, h, w, motion, seed) in [
        (2usize, 5usize, 7usize, 0.05f64, 1u64),
        (1, 16, 40, 0.2, 2),
        (2, 3, 2, 0.1, 3),
        (2, 9, 11, 3.0, 4),
    ] {
        let depth = random([b, 1, h, w], seed, 0.5, 20.0);
        let vec6: Vec<f32> = pseudo_random(6 * b, seed + 10)
            .iter()
            .map(|v| (motion * (2.0 * v - 1.0)) as f32)
            .collect();
        let pose_vals: Vec<f32> = to_vec(pose_vec_to_mat(tensor(vec6, [b, 6])))
            .iter()
            .map(|v| *v as f32)
            .collect();
        let pose = tensor(pose_vals, [b, 3, 4]);
        let intr = Intrinsics::new(
            0.6 * w as f64,
            0.9 * h as f64,
            0.5 * w as f64,
            0.45 * h as f64,
        );
        let (k, k_inv) = Intrinsics::batch_tensors::<B>(&vec![intr; b], &crate::common::dev());
        let fused = warp_value_and_grads(camera_flow_warp, &depth, &pose, (&k, &k_inv), seed + 20);
        let reference = warp_value_and_grads(
            camera_flow_warp_reference,
            &depth,
            &pose,
            (&k, &k_inv),
            seed + 20,
        );
        let case = format!("{b}x{h}x{w}, motion {motion}");
        for (what, f, r) in [
            "pixels",
            "flow",
            "computed depth",
            "valid",
            "d/ddepth",
            "d/dpose",
        ]
        .iter()
        .zip(&fused)
        .zip(&reference)
        .map(|((w, f), r)| (w, f, r))
        {
            let d = rel_diff(f, r);
            assert!(
                d < tol::FUSED_F32_REL,
                "{case} {what}: fused vs reference differ by {d:e} (relative)"
            );
        }
        if motion > 1.0 {
            let valid = &fused[3];
            assert!(
                valid.contains(&0.0) && valid.contains(&1.0),
                "{case}: the large motion puts some pixels out of view and keeps some in"
            );
        }
    }
    assert!(
        cbwloss::kernels::fused_calls() >= calls + 16,
        "the fused path was not taken"
    );
}

#[test]
fn the_allocator_keeps_freed_memory_on_glibc_unless_the_user_tuned_malloc() {
    let tuned = std::env::var("GLIBC_TUNABLES").is_ok_and(|v| v.contains("glibc.malloc."));
    let glibc = cfg!(all(target_os = "linux", target_env = "gnu"));
    assert_eq!(cbwloss::memory::keep_freed_memory(), glibc && !tuned);
}
