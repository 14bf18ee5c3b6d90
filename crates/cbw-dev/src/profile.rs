//! Rough timing of the pieces of a training step (development aid).
use burn::tensor::{Distribution, Tensor};
use cbwloss::{geometry::*, losses::photometric::photometric_error, models::*};
use std::time::Instant;
type B = cbwloss::CpuTrainBackend;
fn t<F: FnMut()>(name: &str, mut f: F) {
    f();
    let s = Instant::now();
    for _ in 0..2 {
        f();
    }
    println!("{name}: {:.0} ms", s.elapsed().as_secs_f64() * 500.0);
}
pub fn main() {
    let d = Default::default();
    let args: Vec<usize> = crate::args()
        .skip(1)
        .map(|a| a.parse().expect("h w"))
        .collect();
    let (h, w) = if args.len() == 2 {
        (args[0], args[1])
    } else {
        (128, 416)
    };
    let net = DepthNetConfig {
        backbone: Backbone::Resnet18,
    }
    .init::<B>(&d);
    for b in [2usize, 6] {
        let x = Tensor::<B, 4>::random([b, 3, h, w], Distribution::Uniform(0.0, 1.0), &d);
        t(&format!("depthnet fwd b{b}"), || {
            let o = net.forward(x.clone());
            let _ = o.disparities[0].clone().into_data();
        });
        t(&format!("depthnet fwd+bwd b{b}"), || {
            let o = net.forward(x.clone());
            let l = o
                .disparities
                .iter()
                .map(|d| d.clone().mean())
                .reduce(|a, b| a + b)
                .unwrap()
                + o.features.mean();
            let _ = l.backward();
        });
    }
    let img =
        Tensor::<B, 4>::random([2, 3, h, w], Distribution::Uniform(0.0, 1.0), &d).require_grad();
    let pix = (Tensor::<B, 4>::random([2, h, w, 2], Distribution::Uniform(0.0, 1.0), &d) * 100.0)
        .require_grad();
    t("grid sample fwd", || {
        let _ = bilinear_sample(img.clone(), pix.clone()).into_data();
    });
    t("grid sample fwd+bwd", || {
        let _ = bilinear_sample(img.clone(), pix.clone()).mean().backward();
    });
    let a =
        Tensor::<B, 4>::random([2, 3, h, w], Distribution::Uniform(0.0, 1.0), &d).require_grad();
    t("photometric fwd+bwd", || {
        let _ = photometric_error(a.clone(), img.clone()).mean().backward();
    });
    let depth =
        (Tensor::<B, 4>::random([2, 1, h, w], Distribution::Uniform(1.0, 10.0), &d)).require_grad();
    t("edge-aware smoothness (depth) fwd+bwd", || {
        let v = cbwloss::losses::smoothness::edge_aware_smoothness(
            cbwloss::losses::smoothness::mean_normalised(depth.clone()),
            img.clone(),
        );
        let _ = v.backward();
    });
    let feats = Tensor::<B, 4>::random([2, 64, h / 2, w / 2], Distribution::Uniform(0.0, 1.0), &d)
        .require_grad();
    let img_half =
        Tensor::<B, 4>::random([2, 3, h / 2, w / 2], Distribution::Uniform(0.0, 1.0), &d);
    t("edge-aware smoothness (features) fwd+bwd", || {
        let v = cbwloss::losses::smoothness::edge_aware_smoothness(feats.clone(), img_half.clone());
        let _ = v.backward();
    });
    let pix_half =
        (Tensor::<B, 4>::random([2, h / 2, w / 2, 2], Distribution::Uniform(0.0, 1.0), &d) * 60.0)
            .require_grad();
    t("feature warp + error fwd+bwd", || {
        let warped = bilinear_sample(feats.clone(), pix_half.clone());
        let e = cbwloss::losses::feature_perception::feature_error(feats.clone(), warped);
        let _ = e.mean().backward();
    });
    let low = Tensor::<B, 4>::random([2, 1, h / 4, w / 4], Distribution::Uniform(0.0, 1.0), &d)
        .require_grad();
    t("bilinear upsample x4 fwd+bwd", || {
        let up = burn::tensor::module::interpolate(
            low.clone(),
            [h, w],
            burn::tensor::ops::InterpolateOptions::new(
                burn::tensor::ops::InterpolateMode::Bilinear,
            ),
        );
        let _ = up.mean().backward();
    });
    let k = Intrinsics::new(240.0, 240.0, 208.0, 64.0);
    let (kt, ki) = Intrinsics::batch_tensors::<B>(&[k, k], &d);
    let pose = pose_vec_to_mat(Tensor::<B, 2>::random(
        [2, 6],
        Distribution::Uniform(-0.01, 0.01),
        &d,
    ));
    t("warp coords fwd+bwd", || {
        let w = camera_flow_warp(depth.clone(), kt.clone(), ki.clone(), pose.clone());
        let _ = w.pixels.mean().backward();
    });
    let pn = CameraNetConfig {
        kind: PoseNetKind::Pn7,
        num_refs: 2,
        init: Default::default(),
    }
    .init::<B>(&d);
    let f = Tensor::<B, 4>::random([2, 9, h, w], Distribution::Uniform(0.0, 1.0), &d);
    t("pn7 fwd+bwd", || {
        let _ = pn.forward(f.clone()).mean().backward();
    });
}
