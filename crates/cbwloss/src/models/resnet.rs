//! ResNet-18/50 encoders with torchvision's parameter names (`conv1`, `bn1`, `layer1.0.conv1`,
//! `layer1.0.downsample.0`, ...), so ImageNet weights load by name (see
//! [`crate::models::depth_net::load_encoder_weights`]).

use burn::{
    module::Module,
    nn::{BatchNorm, BatchNormConfig},
    tensor::{backend::Backend, module::max_pool2d, Device, Tensor},
};
use serde::{Deserialize, Serialize};

use super::conv;
use crate::kernels::batch_norm::{
    batch_norm as bn, batch_norm_add_relu as bn_add_relu, batch_norm_relu as bn_relu,
};
use burn::nn::conv::Conv2d;

/// Which ResNet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Backbone {
    /// ResNet-18 (basic blocks [2, 2, 2, 2]).
    Resnet18,
    /// ResNet-50 (bottleneck blocks [3, 4, 6, 3]).
    Resnet50,
}

impl Backbone {
    /// Blocks per stage.
    pub fn blocks(&self) -> [usize; 4] {
        match self {
            Backbone::Resnet18 => [2, 2, 2, 2],
            Backbone::Resnet50 => [3, 4, 6, 3],
        }
    }

    /// Output channels per stage (stem, layer1..layer4).
    pub fn channels(&self) -> [usize; 5] {
        match self {
            Backbone::Resnet18 => [64, 64, 128, 256, 512],
            Backbone::Resnet50 => [64, 256, 512, 1024, 2048],
        }
    }

    fn expansion(&self) -> usize {
        match self {
            Backbone::Resnet18 => 1,
            Backbone::Resnet50 => 4,
        }
    }

    /// The name used on the command line and in configs.
    pub fn name(&self) -> &'static str {
        match self {
            Backbone::Resnet18 => "resnet18",
            Backbone::Resnet50 => "resnet50",
        }
    }
}

impl std::str::FromStr for Backbone {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "resnet18" => Ok(Backbone::Resnet18),
            "resnet50" => Ok(Backbone::Resnet50),
            _ => Err(format!(
                "unknown backbone `{s}`; expected resnet18 or resnet50"
            )),
        }
    }
}

/// torchvision's `downsample` (a 1x1 strided conv + BN), named `0` and `1` there.
#[derive(Module, Debug)]
pub struct Downsample<B: Backend> {
    /// `downsample.0`.
    pub conv: Conv2d<B>,
    /// `downsample.1`.
    pub bn: BatchNorm<B>,
}

/// A residual block: basic (two 3x3 convs) or bottleneck (1x1, 3x3, 1x1) when `conv3` is set.
#[derive(Module, Debug)]
pub struct Block<B: Backend> {
    pub(crate) conv1: Conv2d<B>,
    pub(crate) bn1: BatchNorm<B>,
    pub(crate) conv2: Conv2d<B>,
    pub(crate) bn2: BatchNorm<B>,
    pub(crate) conv3: Option<Conv2d<B>>,
    pub(crate) bn3: Option<BatchNorm<B>>,
    pub(crate) downsample: Option<Downsample<B>>,
}

impl<B: Backend> Block<B> {
    fn new(kind: Backbone, c_in: usize, planes: usize, stride: usize, device: &Device<B>) -> Self {
        let c_out = planes * kind.expansion();
        let downsample = (stride != 1 || c_in != c_out).then(|| Downsample {
            conv: conv(c_in, c_out, 1, stride, 0, false, device),
            bn: BatchNormConfig::new(c_out).init(device),
        });
        match kind {
            Backbone::Resnet18 => Self {
                conv1: conv(c_in, planes, 3, stride, 1, false, device),
                bn1: BatchNormConfig::new(planes).init(device),
                conv2: conv(planes, planes, 3, 1, 1, false, device),
                bn2: BatchNormConfig::new(planes).init(device),
                conv3: None,
                bn3: None,
                downsample,
            },
            // torchvision's v1.5 bottleneck: the stride sits on the 3x3 conv.
            Backbone::Resnet50 => Self {
                conv1: conv(c_in, planes, 1, 1, 0, false, device),
                bn1: BatchNormConfig::new(planes).init(device),
                conv2: conv(planes, planes, 3, stride, 1, false, device),
                bn2: BatchNormConfig::new(planes).init(device),
                conv3: Some(conv(planes, c_out, 1, 1, 0, false, device)),
                bn3: Some(BatchNormConfig::new(c_out).init(device)),
                downsample,
            },
        }
    }

    /// The block's BatchNorms, in order.
    fn batch_norms_mut(&mut self) -> Vec<&mut BatchNorm<B>> {
        let mut out = vec![&mut self.bn1, &mut self.bn2];
        out.extend(self.bn3.as_mut());
        out.extend(self.downsample.as_mut().map(|d| &mut d.bn));
        out
    }

    fn forward(&self, x: Tensor<B, 4>) -> Tensor<B, 4> {
        let identity = match &self.downsample {
            Some(d) => bn(&d.bn, d.conv.forward(x.clone())),
            None => x.clone(),
        };
        let out = bn_relu(&self.bn1, self.conv1.forward(x));
        // relu(bn(last conv) + identity), one pass at inference.
        match (&self.conv3, &self.bn3) {
            (Some(c3), Some(b3)) => bn_add_relu(
                b3,
                c3.forward(bn_relu(&self.bn2, self.conv2.forward(out))),
                identity,
            ),
            _ => bn_add_relu(&self.bn2, self.conv2.forward(out), identity),
        }
    }
}

/// Configuration of a ResNet encoder.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ResNetConfig {
    /// Which ResNet.
    pub backbone: Backbone,
    /// Input channels (3 for DepthNet; 3·frames for the ResNet pose encoder).
    pub in_channels: usize,
}

impl ResNetConfig {
    /// Builds the encoder with fresh weights.
    pub fn init<B: Backend>(&self, device: &Device<B>) -> ResNet<B> {
        let kind = self.backbone;
        let mut c_in = 64;
        let mut stage = |planes: usize, n: usize, stride: usize| {
            let blocks: Vec<_> = (0..n)
                .map(|i| {
                    let b = Block::new(kind, c_in, planes, if i == 0 { stride } else { 1 }, device);
                    c_in = planes * kind.expansion();
                    b
                })
                .collect();
            blocks
        };
        let [n1, n2, n3, n4] = kind.blocks();
        let layer1 = stage(64, n1, 1);
        let layer2 = stage(128, n2, 2);
        let layer3 = stage(256, n3, 2);
        let layer4 = stage(512, n4, 2);
        ResNet {
            conv1: conv(self.in_channels, 64, 7, 2, 3, false, device),
            bn1: BatchNormConfig::new(64).init(device),
            layer1,
            layer2,
            layer3,
            layer4,
        }
    }
}

/// A ResNet without its classifier.
#[derive(Module, Debug)]
pub struct ResNet<B: Backend> {
    pub(crate) conv1: Conv2d<B>,
    pub(crate) bn1: BatchNorm<B>,
    pub(crate) layer1: Vec<Block<B>>,
    pub(crate) layer2: Vec<Block<B>>,
    pub(crate) layer3: Vec<Block<B>>,
    pub(crate) layer4: Vec<Block<B>>,
}

impl<B: Backend> ResNet<B> {
    /// Every BatchNorm of the encoder (the stem's, then each block's), for code that changes
    /// their running statistics ([`crate::train::recalibrate_batch_norm`]).
    pub fn batch_norms_mut(&mut self) -> Vec<&mut BatchNorm<B>> {
        let mut out = vec![&mut self.bn1];
        for block in self
            .layer1
            .iter_mut()
            .chain(self.layer2.iter_mut())
            .chain(self.layer3.iter_mut())
            .chain(self.layer4.iter_mut())
        {
            out.extend(block.batch_norms_mut());
        }
        out
    }

    /// The five feature maps: the stem (1/2), layer1 (1/4), layer2 (1/8), layer3 (1/16),
    /// layer4 (1/32). `x`: `[B, C_in, H, W]`; channels per [`Backbone::channels`].
    pub fn forward(&self, x: Tensor<B, 4>) -> [Tensor<B, 4>; 5] {
        let stem = bn_relu(&self.bn1, self.conv1.forward(x));
        let pooled = max_pool2d(stem.clone(), [3, 3], [2, 2], [1, 1], [1, 1], false);
        let run = |blocks: &[Block<B>], x: Tensor<B, 4>| blocks.iter().fold(x, |x, b| b.forward(x));
        let f1 = run(&self.layer1, pooled);
        let f2 = run(&self.layer2, f1.clone());
        let f3 = run(&self.layer3, f2.clone());
        let f4 = run(&self.layer4, f3.clone());
        [stem, f1, f2, f3, f4]
    }
}
