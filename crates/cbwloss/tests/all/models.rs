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
        let net = CameraNetConfig {
            kind,
            num_refs: 2,
            init: Default::default(),
        }
        .init::<Inner>(&Default::default());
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
        init: Default::default(),
    }
    .init::<B>(&d);
    assert_eq!(cbwloss::models::trainable_params(&pn7), 1_598_456);
    // burn's num_params also counts BatchNorm running statistics; trainable_params does not.
    assert!(depth.num_params() > cbwloss::models::trainable_params(&depth));
}

/// Writes a `.safetensors` file by hand (8-byte little-endian header length, JSON header,
/// raw little-endian data), so the loader is tested against the format, not against itself.
fn write_safetensors(path: &std::path::Path, tensors: &[(String, Vec<usize>, Vec<f32>)]) {
    let mut header = serde_json::Map::new();
    let mut data: Vec<u8> = Vec::new();
    for (name, shape, values) in tensors {
        let start = data.len();
        for v in values {
            data.extend_from_slice(&v.to_le_bytes());
        }
        header.insert(
            name.clone(),
            serde_json::json!({"dtype": "F32", "shape": shape, "data_offsets": [start, data.len()]}),
        );
    }
    // torchvision state dicts carry an int64 counter per BatchNorm; the loader ignores it.
    let start = data.len();
    data.extend_from_slice(&7i64.to_le_bytes());
    header.insert(
        "bn1.num_batches_tracked".into(),
        serde_json::json!({"dtype": "I64", "shape": [], "data_offsets": [start, data.len()]}),
    );
    let mut json = serde_json::to_string(&header).expect("json");
    while !json.len().is_multiple_of(8) {
        json.push(' ');
    }
    let mut bytes = (json.len() as u64).to_le_bytes().to_vec();
    bytes.extend_from_slice(json.as_bytes());
    bytes.extend_from_slice(&data);
    std::fs::write(path, bytes).expect("write safetensors");
}

/// The torchvision names and shapes of a ResNet-18 (from our encoder through the
/// PyTorch-naming adapter, with torchvision's `downsample.0/1`), plus its classifier.
fn torchvision_resnet18_tensors() -> Vec<(String, Vec<usize>, Vec<f32>)> {
    use burn_store::{BurnToPyTorchAdapter, ModuleSnapshot};
    let net = DepthNetConfig {
        backbone: Backbone::Resnet18,
    }
    .init::<Inner>(&Default::default());
    let mut out: Vec<_> = net
        .encoder
        .collect(None, Some(Box::new(BurnToPyTorchAdapter)), true)
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let name = s
                .full_path()
                .replace("downsample.conv.", "downsample.0.")
                .replace("downsample.bn.", "downsample.1.");
            let shape = s.shape.to_vec();
            let n = shape.iter().product::<usize>();
            let values = pseudo_random(n, 100 + i as u64)
                .iter()
                .map(|v| (v * 0.2 + 0.01) as f32)
                .collect();
            (name, shape, values)
        })
        .collect();
    out.push(("fc.weight".into(), vec![10, 512], vec![0.0; 5120]));
    out.push(("fc.bias".into(), vec![10], vec![0.0; 10]));
    out
}

#[test]
fn torchvision_named_weights_load_into_the_encoder() {
    use burn_store::{BurnToPyTorchAdapter, ModuleSnapshot};
    let tensors = torchvision_resnet18_tensors();
    let names: Vec<&str> = tensors.iter().map(|t| t.0.as_str()).collect();
    for expected in [
        "conv1.weight",
        "bn1.weight",
        "bn1.running_var",
        "layer1.0.conv1.weight",
        "layer2.0.downsample.0.weight",
        "layer4.1.bn2.bias",
    ] {
        assert!(
            names.contains(&expected),
            "torchvision name {expected} in {names:?}"
        );
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let file = tmp.path().join("resnet18.safetensors");
    write_safetensors(&file, &tensors);
    let d = Default::default();
    let net = DepthNetConfig {
        backbone: Backbone::Resnet18,
    }
    .init::<Inner>(&d);
    let loaded = cbwloss::models::depth_net::load_encoder_weights(net, &file, &d).expect("loads");
    let after = loaded
        .encoder
        .collect(None, Some(Box::new(BurnToPyTorchAdapter)), true);
    let mut checked = 0;
    for s in &after {
        let name = s
            .full_path()
            .replace("downsample.conv.", "downsample.0.")
            .replace("downsample.bn.", "downsample.1.");
        let (_, _, want) = tensors
            .iter()
            .find(|t| t.0 == name)
            .expect("every encoder tensor is in the file");
        let got: Vec<f32> = s.to_data().expect("data").to_vec().expect("f32");
        assert_eq!(&got, want, "{name}");
        checked += 1;
    }
    assert_eq!(checked, tensors.len() - 2, "all but fc.weight and fc.bias");

    // A file that lacks tensors (or is another depth of ResNet) is refused, naming the file.
    let partial = tmp.path().join("partial.safetensors");
    write_safetensors(&partial, &tensors[..tensors.len() / 2]);
    let net = DepthNetConfig {
        backbone: Backbone::Resnet18,
    }
    .init::<Inner>(&d);
    let e = cbwloss::models::depth_net::load_encoder_weights(net, &partial, &d)
        .expect_err("incomplete")
        .to_string();
    assert!(
        e.contains("partial.safetensors") && e.contains("missing"),
        "{e}"
    );
    let net = DepthNetConfig {
        backbone: Backbone::Resnet50,
    }
    .init::<Inner>(&d);
    assert!(
        cbwloss::models::depth_net::load_encoder_weights(net, &file, &d).is_err(),
        "RN18 weights into RN50"
    );
}

#[test]
fn elu_matches_the_definition_and_keeps_gradients_finite_for_large_inputs() {
    // burn 0.21's elu gives NaN gradients above x ~ 88 (exp overflows before masking); ours
    // must give d/dx = 1 there, e^x below 0, and the same values.
    let x = crate::common::tensor_f64(vec![100.0, 3.0, 0.5, -1.0, -100.0], [5]).require_grad();
    let y = cbwloss::models::elu(x.clone());
    let grads = y.clone().sum().backward();
    let values = crate::common::to_vec(y);
    let g = crate::common::to_vec(x.grad(&grads).expect("grad"));
    let want_v = [
        100.0,
        3.0,
        0.5,
        (-1.0f64).exp() - 1.0,
        (-100.0f64).exp() - 1.0,
    ];
    let want_g = [1.0, 1.0, 1.0, (-1.0f64).exp(), (-100.0f64).exp()];
    for i in 0..5 {
        assert!(
            (values[i] - want_v[i]).abs() < 1e-12,
            "value {i}: {}",
            values[i]
        );
        assert!(
            g[i].is_finite() && (g[i] - want_g[i]).abs() < 1e-12,
            "grad {i}: {}",
            g[i]
        );
    }
}

#[test]
fn non_finite_gradients_are_found_and_named() {
    use burn::{nn::LinearConfig, optim::GradientsParams};
    let lin = LinearConfig::new(3, 2).init::<crate::common::B>(&crate::common::dev());
    let x = crate::common::tensor(vec![1.0, 2.0, 3.0], [1, 3]);
    let grads = GradientsParams::from_grads(lin.forward(x).sum().backward(), &lin);
    assert!(cbwloss::train::gradients::non_finite_grads(&lin, &grads).is_empty());
    let bad = crate::common::tensor(vec![1.0, f32::INFINITY, 3.0], [1, 3]);
    let grads = GradientsParams::from_grads(lin.forward(bad).sum().backward(), &lin);
    let names = cbwloss::train::gradients::non_finite_grads(&lin, &grads);
    assert_eq!(names.len(), 1, "{names:?}"); // the weight's gradient holds inf; the bias's is 1
}

/// d(sum(W x + b))/dW holds x in each of W's 2 columns and d/db is 1 per output, so with
/// x = (1, 2, 3) the global norm is sqrt(2 (1 + 4 + 9) + 2) = sqrt(30); scaling by 1/2 halves it.
#[test]
fn the_global_gradient_norm_takes_every_tensor_and_scaling_scales_them_all() {
    use burn::{nn::LinearConfig, optim::GradientsParams};
    let lin = LinearConfig::new(3, 2).init::<crate::common::B>(&crate::common::dev());
    let x = crate::common::tensor(vec![1.0, 2.0, 3.0], [1, 3]);
    let mut grads = GradientsParams::from_grads(lin.forward(x).sum().backward(), &lin);
    let norm = cbwloss::train::gradients::global_grad_norm(&lin, &grads).expect("a finite norm");
    assert!((norm - 30f64.sqrt()).abs() < 1e-5, "{norm}");
    cbwloss::train::gradients::scale_grads(&lin, &mut grads, 0.5);
    let half = cbwloss::train::gradients::global_grad_norm(&lin, &grads).expect("a finite norm");
    assert!((half - 30f64.sqrt() / 2.0).abs() < 1e-5, "{half}");
    let bias = grads
        .get::<crate::common::Inner, 1>(lin.bias.as_ref().expect("a bias").id)
        .expect("the bias's gradient");
    assert_eq!(crate::common::to_vec(bias), vec![0.5, 0.5]);
    assert_eq!(
        cbwloss::train::gradients::global_grad_norm(&lin, &GradientsParams::new()),
        None,
        "no gradient, no norm"
    );
}

#[test]
fn pn7_xavier_init_has_zero_biases_and_xavier_bounded_weights() {
    use cbwloss::models::PoseInit;
    let config = |init| CameraNetConfig {
        kind: PoseNetKind::Pn7,
        num_refs: 2,
        init,
    };
    let xavier = config(PoseInit::Xavier).init::<Inner>(&Default::default());
    let uniform = config(PoseInit::Uniform).init::<Inner>(&Default::default());
    // Every conv: biases (1-D) zero; weights (4-D) within sqrt(6 / (fan_in + fan_out)).
    struct Check {
        biases_nonzero: usize,
        weights_outside: usize,
        tensors: usize,
    }
    impl burn::module::ModuleVisitor<Inner> for Check {
        fn visit_float<const D: usize>(
            &mut self,
            p: &burn::module::Param<burn::tensor::Tensor<Inner, D>>,
        ) {
            let t = p.val();
            let v = to_vec(t.clone());
            self.tensors += 1;
            if D == 1 {
                self.biases_nonzero += v.iter().filter(|x| **x != 0.0).count();
            } else {
                let dims = t.dims();
                let (c_out, c_in, k) = (dims[0], dims[1], dims[2]);
                let bound = (6.0 / ((c_in + c_out) * k * k) as f64).sqrt();
                self.weights_outside += v.iter().filter(|x| x.abs() > bound + 1e-7).count();
            }
        }
    }
    let mut c = Check {
        biases_nonzero: 0,
        weights_outside: 0,
        tensors: 0,
    };
    xavier.visit(&mut c);
    assert_eq!(
        c.tensors, 16,
        "7 convs + the 1x1 prediction, weight and bias each"
    );
    assert_eq!((c.biases_nonzero, c.weights_outside), (0, 0));
    let mut u = Check {
        biases_nonzero: 0,
        weights_outside: 0,
        tensors: 0,
    };
    uniform.visit(&mut u);
    assert!(u.biases_nonzero > 0, "the default init draws biases");
}
