//! CameraNet: the relative pose from the target frame to each reference frame.
//!
//! Variants (SPEC §3): PN7 (SfMLearner's seven stride-2 convs), PN7 with GroupNorm ("PN7*"),
//! and a ResNet-18 pose encoder (monodepth2-style decoder). Input: the target and the
//! references concatenated along channels, target first, `[B, 3·(N_ref+1), H, W]`; output:
//! `[B, N_ref, 6]` pose vectors `(tx, ty, tz, rx, ry, rz)` of `T_tgt_to_ref`.

use burn::{
    module::{Initializer, Module},
    nn::{conv::Conv2d, GroupNorm, GroupNormConfig},
    tensor::{activation::relu, backend::Backend, Device, Tensor},
};
use serde::{Deserialize, Serialize};

use super::{
    conv,
    depth_net::{INPUT_MEAN, INPUT_STD},
    resnet::{Backbone, ResNet, ResNetConfig},
};

/// SfMLearner's output scaling of the pose vectors (keeps initial motions small).
pub const POSE_SCALE: f64 = 0.01;
/// PN7's conv channels.
pub const PN7_CHANNELS: [usize; 7] = [16, 32, 64, 128, 256, 256, 256];
/// PN7's kernel sizes.
pub const PN7_KERNELS: [usize; 7] = [7, 5, 3, 3, 3, 3, 3];
/// Groups of PN7*'s GroupNorm layers (every PN7 width is a multiple of 8).
pub const PN7_GROUPS: usize = 8;

/// Which CameraNet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PoseNetKind {
    /// PN7 (default).
    Pn7,
    /// PN7 with GroupNorm after each conv ("PN7*").
    Pn7Gn,
    /// ResNet-18 pose encoder ("RN18").
    Resnet18,
}

impl PoseNetKind {
    /// The name on the command line and in configs.
    pub fn name(&self) -> &'static str {
        match self {
            PoseNetKind::Pn7 => "pn7",
            PoseNetKind::Pn7Gn => "pn7-gn",
            PoseNetKind::Resnet18 => "resnet18",
        }
    }
}

impl std::str::FromStr for PoseNetKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "pn7" => Ok(PoseNetKind::Pn7),
            "pn7-gn" => Ok(PoseNetKind::Pn7Gn),
            "resnet18" => Ok(PoseNetKind::Resnet18),
            _ => Err(format!(
                "unknown pose net `{s}`; expected pn7, pn7-gn or resnet18"
            )),
        }
    }
}

/// How PN7's (and PN7*'s) convolutions are initialised. The paper does not say; the default
/// is SfMLearner's (whose PN7 the paper uses), measured in issue 15: with burn's default the
/// pose net starts as a near-constant, its translations tiny and input-independent, and the
/// photometric loss then shrinks the depth to match them until the depth sigmoid saturates
/// (the collapse of the Baseline preset and of every monodepth2-like recipe); with Xavier none
/// of those collapse, and the full preset keeps improving with steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PoseInit {
    /// burn's (= PyTorch's) default: weights and biases U(±1/sqrt(fan_in)). Through seven
    /// ReLU convolutions the input-dependent part of the output starts far below the biases'.
    Uniform,
    /// Xavier-uniform weights and zero biases, as SfMLearner and SC-SfMLearner initialise PN7
    /// (the default).
    #[default]
    Xavier,
}

impl PoseInit {
    /// The name on the command line and in configs.
    pub fn name(&self) -> &'static str {
        match self {
            PoseInit::Uniform => "uniform",
            PoseInit::Xavier => "xavier",
        }
    }
}

impl std::str::FromStr for PoseInit {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "uniform" => Ok(PoseInit::Uniform),
            "xavier" => Ok(PoseInit::Xavier),
            _ => Err(format!(
                "unknown pose-net initialisation `{s}`; expected uniform or xavier"
            )),
        }
    }
}

/// CameraNet configuration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraNetConfig {
    /// Which network.
    pub kind: PoseNetKind,
    /// Number of reference frames per snippet (2 for 3-frame, 4 for 5-frame snippets).
    pub num_refs: usize,
    /// PN7's initialisation (the RN18 variant ignores it).
    #[serde(default)]
    pub init: PoseInit,
}

/// A PN7 convolution with the chosen initialisation.
fn pn7_conv<B: Backend>(
    c_in: usize,
    c_out: usize,
    k: usize,
    stride: usize,
    init: PoseInit,
    device: &Device<B>,
) -> Conv2d<B> {
    let mut c = conv(c_in, c_out, k, stride, (k - 1) / 2, true, device);
    if init == PoseInit::Xavier {
        let (fan_in, fan_out) = (c_in * k * k, c_out * k * k);
        c.weight = Initializer::XavierUniform { gain: 1.0 }.init_with(
            [c_out, c_in, k, k],
            Some(fan_in),
            Some(fan_out),
            device,
        );
        c.bias = Some(Initializer::Zeros.init([c_out], device));
    }
    c
}

impl CameraNetConfig {
    /// Builds CameraNet with fresh weights.
    pub fn init<B: Backend>(&self, device: &Device<B>) -> CameraNet<B> {
        let c_in = 3 * (self.num_refs + 1);
        let c_out = 6 * self.num_refs;
        match self.kind {
            PoseNetKind::Pn7 | PoseNetKind::Pn7Gn => {
                let mut convs = Vec::new();
                let mut norms = Vec::new();
                let mut prev = c_in;
                for (c, k) in PN7_CHANNELS.iter().zip(PN7_KERNELS) {
                    convs.push(pn7_conv(prev, *c, k, 2, self.init, device));
                    if self.kind == PoseNetKind::Pn7Gn {
                        norms.push(GroupNormConfig::new(PN7_GROUPS, *c).init(device));
                    }
                    prev = *c;
                }
                CameraNet {
                    convs,
                    norms,
                    encoder: None,
                    pred: pn7_conv(prev, c_out, 1, 1, self.init, device),
                    num_refs: self.num_refs,
                }
            }
            PoseNetKind::Resnet18 => {
                let encoder = ResNetConfig {
                    backbone: Backbone::Resnet18,
                    in_channels: c_in,
                }
                .init(device);
                CameraNet {
                    convs: vec![
                        conv(512, 256, 1, 1, 0, true, device),
                        conv(256, 256, 3, 1, 1, true, device),
                        conv(256, 256, 3, 1, 1, true, device),
                    ],
                    norms: Vec::new(),
                    encoder: Some(encoder),
                    pred: conv(256, c_out, 1, 1, 0, true, device),
                    num_refs: self.num_refs,
                }
            }
        }
    }
}

/// CameraNet.
#[derive(Module, Debug)]
pub struct CameraNet<B: Backend> {
    /// PN7: the seven stride-2 convs; RN18: the pose decoder's three convs.
    convs: Vec<Conv2d<B>>,
    /// PN7*: a GroupNorm after each conv (empty otherwise).
    norms: Vec<GroupNorm<B>>,
    /// RN18: the ResNet-18 encoder over the stacked frames.
    encoder: Option<ResNet<B>>,
    /// The 1x1 conv to `6·N_ref` outputs.
    pred: Conv2d<B>,
    num_refs: usize,
}

impl<B: Backend> CameraNet<B> {
    /// The BatchNorms of the RN18 pose encoder (none for PN7 and PN7*).
    pub fn batch_norms_mut(&mut self) -> Vec<&mut burn::nn::BatchNorm<B>> {
        self.encoder
            .as_mut()
            .map(|e| e.batch_norms_mut())
            .unwrap_or_default()
    }

    /// Number of reference frames this network predicts poses for.
    pub fn num_refs(&self) -> usize {
        self.num_refs
    }

    /// `frames`: `[B, 3·(N_ref+1), H, W]` in [0, 1], target first; returns `[B, N_ref, 6]`.
    pub fn forward(&self, frames: Tensor<B, 4>) -> Tensor<B, 3> {
        let [b, ..] = frames.dims();
        let mut x = (frames - INPUT_MEAN) / INPUT_STD;
        if let Some(enc) = &self.encoder {
            let [.., deepest] = enc.forward(x);
            x = deepest;
        }
        for (i, c) in self.convs.iter().enumerate() {
            x = c.forward(x);
            if let Some(n) = self.norms.get(i) {
                x = n.forward(x);
            }
            x = relu(x);
        }
        let out = self.pred.forward(x).mean_dim(3).mean_dim(2); // [B, 6·N_ref, 1, 1]
        out.reshape([b, self.num_refs, 6]) * POSE_SCALE
    }
}
