//! Network shapes and sizes (the paper's parameter counts check the architecture).

use burn::module::Module;
use cbwloss::models::{Backbone, CameraNetConfig, DepthNetConfig, PoseNetKind};

use crate::common::*;

#[test]
fn depthnet_outputs_three_sigmoid_scales_and_stem_features() {
    let net = DepthNetConfig {
        backbone: Backbone::Resnet18,
    }
    .init::<Inner>(&Default::default());
    let x = burn::tensor::Tensor::<Inner, 4>::zeros([2, 3, 64, 96], &Default::default()) + 0.5;
    let out = net.forward(x);
    let dims: Vec<_> = out.disparities.iter().map(|d| d.dims()).collect();
    assert_eq!(dims, vec![[2, 1, 64, 96], [2, 1, 32, 48], [2, 1, 16, 24]]);
    assert_eq!(out.features.dims(), [2, 64, 32, 48]);
    let v = to_vec(out.disparities[0].clone());
    assert!(v.iter().all(|x| *x > 0.0 && *x < 1.0), "sigmoid range");
    let depth = to_vec(out.depth());
    assert!(
        depth.iter().all(|d| *d > 0.099 && *d < 100.1),
        "depth = 1/(10x + 0.01)"
    );
}

#[test]
fn cameranet_variants_output_one_pose_per_reference() {
    for kind in [PoseNetKind::Pn7, PoseNetKind::Pn7Gn, PoseNetKind::Resnet18] {
        let net = CameraNetConfig { kind, num_refs: 2 }.init::<Inner>(&Default::default());
        let x = burn::tensor::Tensor::<Inner, 4>::zeros([2, 9, 64, 96], &Default::default());
        assert_eq!(net.forward(x).dims(), [2, 2, 6], "{kind:?}");
    }
}

fn millions<M: burn::module::Module<B>>(m: &M) -> f64 {
    cbwloss::models::trainable_params(m) as f64 / 1e6
}

#[test]
fn parameter_counts_match_the_paper() {
    let d = dev();
    // SPEC §8: DepthNet RN50 32.52 M (23.51 M encoder + 9.01 M decoder with 3 heads).
    let depth = DepthNetConfig {
        backbone: Backbone::Resnet50,
    }
    .init::<B>(&d);
    assert!(
        (millions(&depth) - 32.52).abs() < tol::PARAMS_MILLIONS,
        "DepthNet RN50: {} M",
        millions(&depth)
    );
    // CameraNet PN7, 5-frame input, 4 poses out: SfMLearner's layers give exactly 1,598,456
    // parameters, which the paper prints (truncated) as 1.59 M.
    let pn7 = CameraNetConfig {
        kind: PoseNetKind::Pn7,
        num_refs: 4,
    }
    .init::<B>(&d);
    assert_eq!(cbwloss::models::trainable_params(&pn7), 1_598_456);
    // burn's num_params also counts BatchNorm running statistics; trainable_params does not.
    assert!(depth.num_params() > cbwloss::models::trainable_params(&depth));
}
