//! DepthNet compiled for CPU inference (`cbwloss::models::fast`) and its convolutions
//! (`cbwloss::kernels::infer_conv`): the same values as direct f64 loops and as the burn forward.

use burn::tensor::{Tensor, TensorData};
use cbwloss::{
    kernels::infer_conv::{ConvLayer, Epilogue, Input, Pad, Part},
    models::{Backbone, DepthNetConfig, FastDepthNet},
};

use crate::common::*;

/// Direct f64 convolution of the logical input (parts concatenated, upsampled, padded).
fn direct(l: &ConvLayer, parts: &[(Vec<f32>, usize, usize)], h: usize, w: usize) -> Vec<f64> {
    let at = |mut c: usize, y: usize, x: usize| -> f64 {
        for (data, ch, up) in parts {
            if c < *ch {
                let (sh, sw) = (h / up, w / up);
                return data[(c * sh + y / up) * sw + x / up] as f64;
            }
            c -= ch;
        }
        unreachable!()
    };
    let (p, k, s) = (
        match l.pad {
            Pad::Zero(p) => p as isize,
            Pad::Reflect1 => 1,
        },
        l.k,
        l.stride,
    );
    let idx = |i: isize, n: usize| -> Option<usize> {
        if i >= 0 && (i as usize) < n {
            Some(i as usize)
        } else if l.pad == Pad::Reflect1 && i == -1 {
            Some(1)
        } else if l.pad == Pad::Reflect1 && i == n as isize {
            Some(n - 2)
        } else {
            None
        }
    };
    let (oh, ow) = l.out_size(h, w);
    let mut out = vec![0.0; l.c_out * oh * ow];
    for co in 0..l.c_out {
        for oy in 0..oh {
            for ox in 0..ow {
                let mut acc = l.bias[co] as f64;
                for c in 0..l.c_in {
                    for ky in 0..k {
                        for kx in 0..k {
                            let y = idx((oy * s + ky) as isize - p, h);
                            let x = idx((ox * s + kx) as isize - p, w);
                            if let (Some(y), Some(x)) = (y, x) {
                                acc += l.weight[((co * l.c_in + c) * k + ky) * k + kx] as f64
                                    * at(c, y, x);
                            }
                        }
                    }
                }
                out[(co * oh + oy) * ow + ox] = acc;
            }
        }
    }
    out
}

fn random_f32(n: usize, seed: u64, lo: f64, hi: f64) -> Vec<f32> {
    pseudo_random(n, seed)
        .into_iter()
        .map(|v| (lo + (hi - lo) * v) as f32)
        .collect()
}

fn rel_diff(got: &[f32], want: &[f64]) -> f64 {
    let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    got.iter()
        .zip(want)
        .map(|(g, w)| (*g as f64 - w).abs())
        .fold(0.0, f64::max)
        / scale
}

#[test]
fn im2col_and_winograd_convolutions_match_a_direct_f64_loop_through_padding_upsampling_and_concatenation(
) {
    // (c_in of the upsampled part, c_in of the skip part, c_out, k, stride, pad, h, w): sizes
    // that are not multiples of 4 (Winograd's partial tiles), both paddings, strides 1 and 2.
    let cases = [
        (8, 8, 16, 3, 1, Pad::Reflect1, 30, 46),
        // Wide enough for runs of eight interior tiles (the gather's fixed-offset path).
        (8, 8, 16, 3, 1, Pad::Reflect1, 20, 120),
        (16, 0, 8, 3, 1, Pad::Zero(1), 12, 100),
        // Enough tiles (420) for blocks of tiles on each thread rather than one wide block.
        (16, 0, 8, 3, 1, Pad::Zero(1), 80, 84),
        (16, 0, 8, 3, 1, Pad::Zero(1), 34, 50),
        (8, 0, 12, 3, 2, Pad::Zero(1), 20, 26),
        (3, 0, 8, 7, 2, Pad::Zero(3), 24, 30),
        (8, 0, 16, 1, 2, Pad::Zero(0), 12, 18),
        (16, 0, 1, 3, 1, Pad::Reflect1, 18, 22),
    ];
    for (i, &(c_up, c_skip, c_out, k, stride, pad, h, w)) in cases.iter().enumerate() {
        let seed = 100 + 10 * i as u64;
        let c_in = c_up + c_skip;
        let weight = random_f32(c_out * c_in * k * k, seed, -0.5, 0.5);
        let bias = random_f32(c_out, seed + 1, -0.2, 0.2);
        let l = ConvLayer::new(c_in, c_out, k, stride, pad, weight, bias);
        // The first part is read nearest-upsampled x2 when there is a skip part.
        let up = if c_skip > 0 { 2 } else { 1 };
        let mut parts = vec![(
            random_f32(c_up * (h / up) * (w / up), seed + 2, -1.0, 1.0),
            c_up,
            up,
        )];
        if c_skip > 0 {
            parts.push((random_f32(c_skip * h * w, seed + 3, -1.0, 1.0), c_skip, 1));
        }
        let want = direct(&l, &parts, h, w);
        let views: Vec<Part> = parts
            .iter()
            .map(|(data, channels, up)| Part {
                data,
                channels: *channels,
                up: *up,
            })
            .collect();
        let input = Input {
            parts: &views,
            h,
            w,
        };
        for winograd in [false, true] {
            let (got, _) = l.forward_with(input, Epilogue::Linear, winograd);
            let d = rel_diff(&got, &want);
            let tol = if winograd {
                tol::WINOGRAD_F32_REL
            } else {
                tol::CONV_F32_REL
            };
            assert!(d <= tol, "case {i} (winograd allowed: {winograd}): {d:e}");
        }
    }
}

#[test]
fn convolution_epilogues_apply_the_activation_and_the_residual_as_the_output_is_written() {
    let (c, h, w) = (8, 16, 20);
    let l = ConvLayer::new(
        c,
        c,
        3,
        1,
        Pad::Zero(1),
        random_f32(c * c * 9, 7, -0.5, 0.5),
        random_f32(c, 8, -0.2, 0.2),
    );
    let x = random_f32(c * h * w, 9, -1.0, 1.0);
    let residual = random_f32(c * h * w, 10, -1.0, 1.0);
    let parts = [Part {
        data: &x,
        channels: c,
        up: 1,
    }];
    let input = Input {
        parts: &parts,
        h,
        w,
    };
    let (linear, _) = l.forward(input, Epilogue::Linear);
    let check = |epi: Epilogue, f: &dyn Fn(f32, usize) -> f32| {
        let (got, _) = l.forward(input, epi);
        for (i, (g, v)) in got.iter().zip(&linear).enumerate() {
            let want = f(*v, i);
            assert!(
                (g - want).abs() <= 1e-6 * (1.0 + want.abs()),
                "{epi:?} at {i}: {g} vs {want}"
            );
        }
    };
    check(Epilogue::Relu, &|v, _| v.max(0.0));
    check(Epilogue::AddRelu(&residual), &|v, i| {
        (v + residual[i]).max(0.0)
    });
    check(Epilogue::Elu, &|v, _| {
        if v > 0.0 {
            v
        } else {
            v.exp() - 1.0
        }
    });
    check(Epilogue::SigmoidDepth, &|v, _| {
        1.0 / (10.0 / (1.0 + (-v).exp()) + 0.01)
    });
}

/// A DepthNet whose BatchNorms have statistics and affine maps far from the identity (a fresh
/// one has mean 0, variance 1, γ 1, β 0, which folding would leave unchanged).
fn net_with_statistics(backbone: Backbone) -> cbwloss::models::DepthNet<Inner> {
    let dev = Default::default();
    let mut net = DepthNetConfig { backbone }.init::<Inner>(&dev);
    for (i, bn) in net.encoder.batch_norms_mut().into_iter().enumerate() {
        let c = bn.gamma.val().dims()[0];
        let v = |seed: u64, lo: f64, hi: f64| {
            Tensor::<Inner, 1>::from_data(
                TensorData::new(random_f32(c, 1000 + 10 * i as u64 + seed, lo, hi), [c]),
                &dev,
            )
        };
        bn.running_mean = burn::module::RunningState::new(v(0, -0.3, 0.3));
        bn.running_var = burn::module::RunningState::new(v(1, 0.5, 2.0));
        bn.gamma = burn::module::Param::from_tensor(v(2, 0.5, 1.5));
        bn.beta = burn::module::Param::from_tensor(v(3, -0.2, 0.2));
    }
    net
}

#[test]
fn the_compiled_depthnet_gives_the_burn_forwards_finest_depth() {
    let (n, h, w) = (2, 96, 160);
    for backbone in [Backbone::Resnet18, Backbone::Resnet50] {
        let net = net_with_statistics(backbone);
        let images = random_f32(n * 3 * h * w, 42, 0.0, 1.0);
        let x = Tensor::<Inner, 4>::from_data(
            TensorData::new(images.clone(), [n, 3, h, w]),
            &Default::default(),
        );
        let want = to_vec(net.forward(x).depth());
        let got = FastDepthNet::new(&net).unwrap().depth(&images, n, h, w);
        assert_eq!(got.len(), want.len());
        let worst = got
            .iter()
            .zip(&want)
            .map(|(g, w)| (*g as f64 - w).abs() / w.abs())
            .fold(0.0, f64::max);
        assert!(
            worst <= tol::FAST_DEPTH_REL,
            "{backbone:?}: worst relative depth difference {worst:e}"
        );
    }
}
