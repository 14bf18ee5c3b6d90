//! Prints the trainable parameter counts of the networks (compare SPEC §8).
use cbwloss::models::*;
pub fn main() {
    let d = Default::default();
    type B = cbwloss::CpuTrainBackend;
    for b in [Backbone::Resnet18, Backbone::Resnet50] {
        let n = DepthNetConfig { backbone: b }.init::<B>(&d);
        println!(
            "DepthNet {}: {:.2} M",
            b.name(),
            trainable_params(&n) as f64 / 1e6
        );
    }
    for k in [PoseNetKind::Pn7, PoseNetKind::Pn7Gn, PoseNetKind::Resnet18] {
        let n = CameraNetConfig {
            kind: k,
            num_refs: 4,
            init: Default::default(),
        }
        .init::<B>(&d);
        println!(
            "CameraNet {} (5-frame): {:.2} M",
            k.name(),
            trainable_params(&n) as f64 / 1e6
        );
    }
}
