//! The CbwLoss (paper eq. cbwloss, total): `L_total = L_photo^biw + L_feat^bi + L_dsc^bi + L_s^bi`,
//! combined from the term modules into a typed breakdown of named terms.
//!
//! Longer than 600 lines as one idea: the paper's total loss, term by term in both directions;
//! each term's computation is in its own module.
//!
//! Directions: **ref->tgt** lives on the target grid (the target depth and `T_tgt_to_ref` warp
//! `I_ref` into `Î_tgt`); **tgt->ref** lives on the reference grid (the reference depth and
//! `T_ref_to_tgt` warp `I_tgt` into `Î_ref`). Aggregation: see [`crate::losses`].

use burn::tensor::{
    backend::Backend,
    module::interpolate,
    ops::{InterpolateMode, InterpolateOptions},
    Tensor, TensorData,
};
use serde::{Deserialize, Serialize};

use super::{
    depth_structure::{adaptive_weights, depth_diff, depth_diff_local, depth_diff_relative},
    feature_perception::feature_error,
    occlusion::{occlusion_mask, valid_weight},
    options::{Automask, AutomaskPhase, DscEpsilon, LossConfig, SmoothnessOn},
    photometric::photometric_error,
    reduce::masked_mean,
    smoothness::{edge_aware_smoothness, mean_normalised},
    LossWeights,
};
use crate::geometry::{bilinear_sample, camera_flow_warp, Warp};

/// The named terms of the loss breakdown (each already multiplied by its λ).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TermName {
    /// λp_tgt · weighted photometric loss, ref->tgt.
    PhotoTgt,
    /// λp_ref · weighted photometric loss, tgt->ref.
    PhotoRef,
    /// λdsc_tgt · depth structure consistency, ref->tgt.
    DscTgt,
    /// λdsc_ref · depth structure consistency, tgt->ref.
    DscRef,
    /// λfeat_tgt · feature perception, ref->tgt.
    FeatTgt,
    /// λfeat_ref · feature perception, tgt->ref.
    FeatRef,
    /// λd_tgt · edge-aware depth smoothness of the target.
    SmoothDepthTgt,
    /// λd_ref · edge-aware depth smoothness of the references.
    SmoothDepthRef,
    /// λf_tgt · edge-aware feature smoothness of the target.
    SmoothFeatTgt,
    /// λf_ref · edge-aware feature smoothness of the references.
    SmoothFeatRef,
    /// Beyond the paper: the scale gauge, `w · (mean ln ẑ)²` on the target's finest depth
    /// ([`LossConfig::scale_gauge`]).
    ScaleGauge,
}

impl TermName {
    /// Every term, in a fixed order (logs and tables use it).
    pub const ALL: [TermName; 11] = [
        TermName::PhotoTgt,
        TermName::PhotoRef,
        TermName::DscTgt,
        TermName::DscRef,
        TermName::FeatTgt,
        TermName::FeatRef,
        TermName::SmoothDepthTgt,
        TermName::SmoothDepthRef,
        TermName::SmoothFeatTgt,
        TermName::SmoothFeatRef,
        TermName::ScaleGauge,
    ];

    /// The term's name in logs (`photo_tgt`, ...).
    pub fn name(&self) -> &'static str {
        match self {
            TermName::PhotoTgt => "photo_tgt",
            TermName::PhotoRef => "photo_ref",
            TermName::DscTgt => "dsc_tgt",
            TermName::DscRef => "dsc_ref",
            TermName::FeatTgt => "feat_tgt",
            TermName::FeatRef => "feat_ref",
            TermName::SmoothDepthTgt => "smooth_depth_tgt",
            TermName::SmoothDepthRef => "smooth_depth_ref",
            TermName::SmoothFeatTgt => "smooth_feat_tgt",
            TermName::SmoothFeatRef => "smooth_feat_ref",
            TermName::ScaleGauge => "scale_gauge",
        }
    }

    fn index(&self) -> usize {
        Self::ALL.iter().position(|t| t == self).unwrap_or(0)
    }
}

/// Everything the loss needs for one batch of snippets.
#[derive(Debug, Clone)]
pub struct LossInputs<B: Backend> {
    /// The target frames, `[B, 3, H, W]` in [0, 1].
    pub tgt_image: Tensor<B, 4>,
    /// The reference frames, `N_ref × [B, 3, H, W]`.
    pub ref_images: Vec<Tensor<B, 4>>,
    /// Target depth per scale, each upsampled to the input resolution, `S × [B, 1, H, W]`.
    pub tgt_depth: Vec<Tensor<B, 4>>,
    /// Reference depth `[ref][scale]`, each `[B, 1, H, W]`; empty when no active term needs it.
    pub ref_depth: Vec<Vec<Tensor<B, 4>>>,
    /// Target encoder features at max resolution, `[B, C, h, w]`.
    pub tgt_features: Tensor<B, 4>,
    /// Reference encoder features, `N_ref × [B, C, h, w]`; empty when not needed.
    pub ref_features: Vec<Tensor<B, 4>>,
    /// Intrinsics at the input resolution, `[B, 3, 3]`.
    pub k: Tensor<B, 3>,
    /// Their inverse, `[B, 3, 3]`.
    pub k_inv: Tensor<B, 3>,
    /// `T_tgt_to_ref` per reference, `N_ref × [B, 3, 4]`.
    pub tgt_to_ref: Vec<Tensor<B, 3>>,
    /// `T_ref_to_tgt` per reference, `N_ref × [B, 3, 4]`.
    pub ref_to_tgt: Vec<Tensor<B, 3>>,
}

/// Per-pixel maps of one direction at the finest scale (for pictures). A field is `None` when
/// its term was not computed.
#[derive(Debug, Clone)]
pub struct DirectionMaps<B: Backend> {
    /// Which reference frame (index into the snippet's references).
    pub reference: usize,
    /// The synthesized image on this grid, `[B, 3, H, W]`.
    pub synthesized: Option<Tensor<B, 4>>,
    /// The photometric error `L_photo`, `[B, 1, H, W]`.
    pub photometric: Option<Tensor<B, 4>>,
    /// The occlusion mask (1 = occluded), `[B, 1, H, W]`.
    pub occlusion: Option<Tensor<B, 4>>,
    /// The depth structure difference, `[B, 1, H, W]`.
    pub depth_diff: Option<Tensor<B, 4>>,
    /// The adaptive weights `W_aw`, `[B, 1, H, W]`.
    pub adaptive_weights: Option<Tensor<B, 4>>,
    /// The in-view validity mask, `[B, 1, H, W]`.
    pub valid: Tensor<B, 4>,
    /// The camera flow from this grid into the other frame, `[B, 2, H, W]`.
    pub flow: Tensor<B, 4>,
    /// The computed depth `ẑ` of this grid's points in the other camera, `[B, 1, H, W]`.
    pub computed_depth: Tensor<B, 4>,
}

/// The loss split into its named terms; terms with λ = 0 are `None` (never computed).
#[derive(Debug, Clone)]
pub struct LossBreakdown<B: Backend> {
    terms: [Option<Tensor<B, 1>>; 11],
    /// The sum of all computed terms, `[1]`.
    pub total: Tensor<B, 1>,
}

impl<B: Backend> LossBreakdown<B> {
    /// One term, `[1]`, or `None` when its weight is 0.
    pub fn get(&self, name: TermName) -> Option<&Tensor<B, 1>> {
        self.terms[name.index()].as_ref()
    }

    /// The computed terms with their names.
    pub fn iter(&self) -> impl Iterator<Item = (TermName, &Tensor<B, 1>)> {
        TermName::ALL
            .iter()
            .zip(self.terms.iter())
            .filter_map(|(n, t)| t.as_ref().map(|t| (*n, t)))
    }

    /// The values on the host, for logging.
    pub fn values(&self) -> LossValues {
        let scalar = |t: &Tensor<B, 1>| t.clone().into_data().to_vec::<f32>().map(|v| v[0]);
        LossValues {
            total: scalar(&self.total).unwrap_or(f32::NAN),
            terms: self
                .iter()
                .map(|(n, t)| (n, scalar(t).unwrap_or(f32::NAN)))
                .collect(),
        }
    }
}

/// Loss values on the host.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LossValues {
    /// The total loss.
    pub total: f32,
    /// The computed terms, in [`TermName::ALL`] order.
    pub terms: Vec<(TermName, f32)>,
}

impl LossValues {
    /// The first non-finite value (`"total"` or a term name) and its value.
    pub fn first_non_finite(&self) -> Option<(&'static str, f32)> {
        self.terms
            .iter()
            .find(|(_, v)| !v.is_finite())
            .map(|(n, v)| (n.name(), *v))
            .or_else(|| (!self.total.is_finite()).then_some(("total", self.total)))
    }

    /// One term's value.
    pub fn get(&self, name: TermName) -> Option<f32> {
        self.terms.iter().find(|(n, _)| *n == name).map(|(_, v)| *v)
    }
}

/// The loss and, when requested, its per-pixel maps.
#[derive(Debug, Clone)]
pub struct LossOutput<B: Backend> {
    /// The named terms and the total.
    pub breakdown: LossBreakdown<B>,
    /// Maps of the ref->tgt direction at the finest scale, one per reference.
    pub tgt_maps: Vec<DirectionMaps<B>>,
    /// Maps of the tgt->ref direction at the finest scale, one per reference.
    pub ref_maps: Vec<DirectionMaps<B>>,
}

/// The CbwLoss with its weights.
#[derive(Debug, Clone)]
pub struct CbwLoss {
    /// The λ of every term.
    pub weights: LossWeights,
    /// The `[loss]` settings it was built from (its choices beyond the paper).
    pub options: LossConfig,
    /// Which of the auto-mask's phases it computes (with `options.automask`).
    pub phase: AutomaskPhase,
    /// Keep the finest-scale per-pixel maps in the output.
    pub collect_maps: bool,
}

impl LossConfig {
    /// The loss these settings describe, in its auto-masked phase.
    pub fn build(&self) -> CbwLoss {
        CbwLoss::with_options(self.resolved_weights(), *self)
    }
}

/// The four weights of one direction.
#[derive(Debug, Clone, Copy)]
struct DirectionWeights {
    photo: f64,
    occ: f64,
    aw: f64,
    dsc: f64,
}

struct DirectionResult<B: Backend> {
    photo: Option<PhotoPieces<B>>,
    dsc: Option<Tensor<B, 1>>,
    maps: DirectionMaps<B>,
}

/// The photometric term of one direction and reference before its reduction.
struct PhotoPieces<B: Backend> {
    /// `M_valid · W_aw · L_photo`, `[B, 1, H, W]`.
    weighted: Tensor<B, 4>,
    /// `L_photo` alone (the per-pixel minimum and the auto-mask compare it), `[B, 1, H, W]`.
    raw: Tensor<B, 4>,
    /// In-view pixels, `[B, 1, H, W]`.
    valid: Tensor<B, 4>,
    /// With the auto-mask: the identity error the warped error is compared with (raised out of
    /// reach where the rigid flow is below `automask_min_flow`), `[B, 1, H, W]`, no gradient.
    identity: Option<Tensor<B, 4>>,
}

/// 1 where a pixel's error is not among the `fraction` largest of its image (`[B, 1, H, W]`,
/// no gradient): with k = round(fraction · H·W), pixels above each image's (k+1)-th largest
/// error are left out, so k of them when the errors differ, and none where they tie.
pub fn inlier_mask<B: Backend>(error: Tensor<B, 4>, fraction: f64) -> Tensor<B, 4> {
    let [b, c, h, w] = error.dims();
    let n = c * h * w;
    let k = ((fraction * n as f64).round() as usize).min(n.saturating_sub(1));
    let error = error.detach();
    if k == 0 {
        return error.ones_like();
    }
    let threshold = error
        .clone()
        .reshape([b, n])
        .sort_descending(1) // (burn's autodiff has no topk; the tensor is detached anyway)
        .narrow(1, k, 1)
        .reshape([b, 1, 1, 1])
        .expand([b, c, h, w]);
    error.lower_equal(threshold).float()
}

/// Offset that takes out-of-view pixels out of the per-pixel minimum (photometric errors are
/// at most ~1).
const OUT_OF_VIEW_ERROR: f64 = 1e3;

#[derive(Default)]
struct Accumulator<B: Backend> {
    terms: [Option<Tensor<B, 1>>; 11],
}

impl<B: Backend> Accumulator<B> {
    fn add(&mut self, name: TermName, value: Tensor<B, 1>) {
        let slot = &mut self.terms[name.index()];
        *slot = Some(match slot.take() {
            Some(v) => v + value,
            None => value,
        });
    }

    fn add_opt(&mut self, name: TermName, value: Option<Tensor<B, 1>>) {
        if let Some(v) = value {
            self.add(name, v);
        }
    }

    fn finish(self, device: &burn::tensor::Device<B>) -> LossBreakdown<B> {
        let total = self
            .terms
            .iter()
            .flatten()
            .cloned()
            .reduce(|a, b| a + b)
            .unwrap_or_else(|| Tensor::zeros([1], device));
        LossBreakdown {
            terms: self.terms,
            total,
        }
    }
}

impl CbwLoss {
    /// A loss with the given weights, without map collection.
    pub fn new(weights: LossWeights) -> Self {
        Self::with_options(weights, LossConfig::default())
    }

    /// A loss with the given weights and the other settings of `options` (whose own weights
    /// and preset give way to `weights`), in the auto-masked phase, without map collection.
    pub fn with_options(weights: LossWeights, options: LossConfig) -> Self {
        Self {
            weights,
            options: LossConfig {
                weights: Some(weights),
                ..options
            },
            phase: AutomaskPhase::Masked,
            collect_maps: false,
        }
    }

    /// The same loss in another of the auto-mask's phases.
    pub fn in_phase(&self, phase: AutomaskPhase) -> Self {
        Self {
            phase,
            ..self.clone()
        }
    }

    /// The auto-mask in force: `[loss.automask]` outside its unmasked phase, with the release
    /// quantile in its released phase.
    fn active_automask(&self) -> Option<Automask> {
        let a = self.options.automask?;
        match self.phase {
            AutomaskPhase::Masked => Some(Automask {
                release_quantile: 0.0,
                ..a
            }),
            AutomaskPhase::Released => Some(a),
            AutomaskPhase::Unmasked => None,
        }
    }

    /// The ref->tgt photometric term over every reference: one masked mean per reference, or
    /// (with `min_reprojection`) N_ref times one masked mean of the per-pixel minimum. Each piece's
    /// `identity`: the unwarped photometric error when auto-masking: where it is not above the
    /// warped error, the pixel contributes the identity error (no gradient) instead, as in
    /// monodepth2, whose loss is the mean of `min(warped errors, identity errors)` over all
    /// pixels. Returns `[1]` (without λ).
    fn reduce_photo<B: Backend>(&self, pieces: Vec<PhotoPieces<B>>) -> Option<Tensor<B, 1>> {
        let automasked = |weighted: Tensor<B, 4>, raw: Tensor<B, 4>, id: Tensor<B, 4>| {
            let keep = raw.lower(id.clone()).float().detach();
            weighted * keep.clone() + id * (-keep + 1.0)
        };
        let fraction = self.options.photo_outlier_fraction;
        let inliers = |weighted: Tensor<B, 4>, raw: Tensor<B, 4>, valid: Tensor<B, 4>| {
            if fraction > 0.0 {
                let keep = inlier_mask(raw * valid.clone(), fraction);
                (weighted * keep.clone(), valid * keep)
            } else {
                (weighted, valid)
            }
        };
        if !self.options.min_reprojection || pieces.len() < 2 {
            return pieces
                .into_iter()
                .map(|p| {
                    let weighted = match p.identity {
                        Some(id) => automasked(p.weighted, p.raw.clone(), id),
                        None => p.weighted,
                    };
                    let (weighted, valid) = inliers(weighted, p.raw, p.valid);
                    masked_mean(weighted, valid)
                })
                .reduce(|a, b| a + b);
        }
        let raw: Vec<Tensor<B, 4>> = pieces
            .iter()
            .map(|p| p.raw.clone() + (-p.valid.clone() + 1.0) * OUT_OF_VIEW_ERROR)
            .collect();
        let min_raw = Tensor::cat(raw.clone(), 1).min_dim(1); // [B, 1, H, W]
        let picks: Vec<Tensor<B, 4>> = raw
            .iter()
            .map(|r| r.clone().lower_equal(min_raw.clone()).float().detach())
            .collect();
        let count = picks
            .iter()
            .cloned()
            .reduce(|a, b| a + b)
            .map(|c| c.clamp_min(1.0))?;
        let mut weighted = pieces
            .iter()
            .zip(&picks)
            .map(|(p, k)| p.weighted.clone() * k.clone())
            .reduce(|a, b| a + b)?
            / count;
        let valid = min_raw
            .clone()
            .lower_elem(OUT_OF_VIEW_ERROR * 0.5)
            .float()
            .detach();
        let ids: Option<Vec<Tensor<B, 4>>> = pieces.iter().map(|p| p.identity.clone()).collect();
        if let Some(ids) = ids {
            let min_id = Tensor::cat(ids, 1).min_dim(1);
            weighted = automasked(weighted, min_raw.clone(), min_id);
        }
        let (weighted, valid) = inliers(weighted, min_raw, valid);
        Some(masked_mean(weighted, valid) * pieces.len() as f64)
    }

    /// Computes every active term for a batch.
    ///
    /// Panics only on inconsistent inputs built by the caller (a term needs reference depth or
    /// features that were not provided): [`LossWeights::needs_reference_depth`] says when.
    pub fn forward<B: Backend>(&self, x: &LossInputs<B>) -> LossOutput<B> {
        let w = &self.weights;
        let device = x.tgt_image.device();
        let scales = x.tgt_depth.len().max(1) as f64;
        let mut acc = Accumulator::<B>::default();
        let mut tgt_maps = Vec::new();
        let mut ref_maps = Vec::new();
        let tgt_dir = DirectionWeights {
            photo: w.photo_tgt,
            occ: w.occ_tgt,
            aw: w.aw_tgt,
            dsc: w.dsc_tgt,
        };
        let ref_dir = DirectionWeights {
            photo: w.photo_ref,
            occ: w.occ_ref,
            aw: w.aw_ref,
            dsc: w.dsc_ref,
        };
        let need_b =
            tgt_dir.photo > 0.0 || tgt_dir.dsc > 0.0 || (ref_dir.photo > 0.0 && ref_dir.occ > 0.0);
        let need_f =
            ref_dir.photo > 0.0 || ref_dir.dsc > 0.0 || (tgt_dir.photo > 0.0 && tgt_dir.occ > 0.0);

        // The auto-mask's identity errors: the unwarped reference against the target (the same
        // map on either grid: the error is symmetric). They do not depend on the scale.
        let active = self.active_automask();
        let identity: Option<Vec<Tensor<B, 4>>> = active.is_some().then(|| {
            x.ref_images
                .iter()
                .map(|r| photometric_error(x.tgt_image.clone(), r.clone()).detach())
                .collect()
        });
        // The auto-mask of reference `i`'s directions.
        let automask = |i: usize| {
            identity.as_ref().zip(active).map(|(v, a)| AutoMask {
                identity: &v[i],
                dsc: a.dsc,
                min_flow: a.min_flow,
                margin: a.margin,
                far_quantile: a.release_quantile,
            })
        };
        let smooth_input = |d: Tensor<B, 4>| match self.options.smoothness_on {
            SmoothnessOn::Depth => mean_normalised(d),
            SmoothnessOn::Disparity => mean_normalised(d.recip()),
        };
        for (s, d_tgt) in x.tgt_depth.iter().enumerate() {
            if w.smooth_depth_tgt > 0.0 {
                let v = edge_aware_smoothness(smooth_input(d_tgt.clone()), x.tgt_image.clone());
                acc.add(TermName::SmoothDepthTgt, v * (w.smooth_depth_tgt / scales));
            }
            let mut tgt_photo = Vec::new();
            for (i, i_ref) in x.ref_images.iter().enumerate() {
                let d_ref = x.ref_depth.get(i).map(|v| v[s].clone());
                let warp_b = need_b.then(|| {
                    camera_flow_warp(
                        d_tgt.clone(),
                        x.k.clone(),
                        x.k_inv.clone(),
                        x.tgt_to_ref[i].clone(),
                    )
                });
                let warp_f = need_f.then(|| {
                    let d = d_ref
                        .clone()
                        .expect("reference depth needed by an active term");
                    camera_flow_warp(d, x.k.clone(), x.k_inv.clone(), x.ref_to_tgt[i].clone())
                });
                if let Some(wb) = &warp_b {
                    let r = direction(
                        &x.tgt_image,
                        i_ref,
                        Some(d_tgt),
                        d_ref.as_ref(),
                        wb,
                        warp_f.as_ref(),
                        tgt_dir,
                        i,
                        self.options.dsc_epsilon,
                        automask(i),
                    );
                    tgt_photo.extend(r.photo);
                    acc.add_opt(TermName::DscTgt, r.dsc.map(|v| v / scales));
                    if self.collect_maps && s == 0 {
                        tgt_maps.push(r.maps);
                    }
                }
                if let Some(wf) = &warp_f {
                    let r = direction(
                        i_ref,
                        &x.tgt_image,
                        d_ref.as_ref(),
                        Some(d_tgt),
                        wf,
                        warp_b.as_ref(),
                        ref_dir,
                        i,
                        self.options.dsc_epsilon,
                        automask(i),
                    );
                    let photo = r.photo.and_then(|p| self.reduce_photo(vec![p]));
                    acc.add_opt(
                        TermName::PhotoRef,
                        photo.map(|v| v * (ref_dir.photo / scales)),
                    );
                    acc.add_opt(TermName::DscRef, r.dsc.map(|v| v / scales));
                    if self.collect_maps && s == 0 {
                        ref_maps.push(r.maps);
                    }
                }
                if w.smooth_depth_ref > 0.0 {
                    let d = d_ref.expect("reference depth needed by smooth_depth_ref");
                    let v = edge_aware_smoothness(smooth_input(d), i_ref.clone());
                    acc.add(TermName::SmoothDepthRef, v * (w.smooth_depth_ref / scales));
                }
            }
            let photo = self.reduce_photo(tgt_photo);
            acc.add_opt(
                TermName::PhotoTgt,
                photo.map(|v| v * (tgt_dir.photo / scales)),
            );
        }
        self.feature_terms(x, &mut acc);
        if self.options.scale_gauge > 0.0 {
            if let Some(d) = x.tgt_depth.first() {
                let log_mean = d.clone().clamp_min(1e-6).log().mean(); // [1]
                acc.add(
                    TermName::ScaleGauge,
                    log_mean.powi_scalar(2) * self.options.scale_gauge,
                );
            }
        }
        LossOutput {
            breakdown: acc.finish(&device),
            tgt_maps,
            ref_maps,
        }
    }

    /// Feature perception and feature smoothness, at the feature resolution.
    fn feature_terms<B: Backend>(&self, x: &LossInputs<B>, acc: &mut Accumulator<B>) {
        let w = &self.weights;
        if w.feat_tgt <= 0.0
            && w.feat_ref <= 0.0
            && w.smooth_feat_tgt <= 0.0
            && w.smooth_feat_ref <= 0.0
        {
            return;
        }
        let [_, _, h, wd] = x.tgt_image.dims();
        let [_, _, hf, wf] = x.tgt_features.dims();
        let (k, k_inv) =
            scaled_intrinsics(&x.k, &x.k_inv, hf as f64 / h as f64, wf as f64 / wd as f64);
        let resize = |t: &Tensor<B, 4>| resize_bilinear(t.clone(), hf, wf);
        let d_tgt = resize(&x.tgt_depth[0]);
        if w.smooth_feat_tgt > 0.0 {
            let v = edge_aware_smoothness(x.tgt_features.clone(), resize(&x.tgt_image));
            acc.add(TermName::SmoothFeatTgt, v * w.smooth_feat_tgt);
        }
        for i in 0..x.ref_images.len() {
            if w.feat_tgt > 0.0 {
                let warp = camera_flow_warp(
                    d_tgt.clone(),
                    k.clone(),
                    k_inv.clone(),
                    x.tgt_to_ref[i].clone(),
                );
                let warped = bilinear_sample(x.ref_features[i].clone(), warp.pixels);
                let err = feature_error(x.tgt_features.clone(), warped);
                acc.add(TermName::FeatTgt, masked_mean(err, warp.valid) * w.feat_tgt);
            }
            if w.feat_ref > 0.0 {
                let d_ref = resize(&x.ref_depth[i][0]);
                let warp =
                    camera_flow_warp(d_ref, k.clone(), k_inv.clone(), x.ref_to_tgt[i].clone());
                let warped = bilinear_sample(x.tgt_features.clone(), warp.pixels);
                let err = feature_error(x.ref_features[i].clone(), warped);
                acc.add(TermName::FeatRef, masked_mean(err, warp.valid) * w.feat_ref);
            }
            if w.smooth_feat_ref > 0.0 {
                let v = edge_aware_smoothness(x.ref_features[i].clone(), resize(&x.ref_images[i]));
                acc.add(TermName::SmoothFeatRef, v * w.smooth_feat_ref);
            }
        }
    }
}

/// The auto-mask of one reference's directions.
#[derive(Debug)]
struct AutoMask<'a, B: Backend> {
    /// The unwarped photometric error, `[B, 1, H, W]`, no gradient.
    identity: &'a Tensor<B, 4>,
    /// Whether the masked pixels leave the DSC too ([`Automask::dsc`]).
    dsc: bool,
    /// [`Automask::min_flow`].
    min_flow: f64,
    /// [`Automask::margin`].
    margin: f64,
    /// [`Automask::release_quantile`] in the released phase, else 0.
    far_quantile: f64,
}

/// The photometric and DSC terms of one direction, on the grid of `here`.
///
/// `warp` maps this grid into the other frame; `other_warp` maps the other frame's grid back
/// (its flow, sampled at `warp.pixels`, is the opposite flow of the occlusion check).
#[allow(clippy::too_many_arguments)]
fn direction<B: Backend>(
    here: &Tensor<B, 4>,
    there: &Tensor<B, 4>,
    depth_here: Option<&Tensor<B, 4>>,
    depth_there: Option<&Tensor<B, 4>>,
    warp: &Warp<B>,
    other_warp: Option<&Warp<B>>,
    l: DirectionWeights,
    reference: usize,
    epsilon: DscEpsilon,
    automask: Option<AutoMask<'_, B>>,
) -> DirectionResult<B> {
    // The identity error this direction's warped error is compared with: raised by the
    // margin, and out of reach (so the pixel is kept) where the rigid flow is below the gate
    // or the pixel's own depth is beyond the far quantile.
    let identity = automask.as_ref().map(|a| {
        let id = if a.margin > 0.0 {
            a.identity.clone() * (1.0 + a.margin)
        } else {
            a.identity.clone()
        };
        let id = if a.min_flow > 0.0 {
            let speed2 = (warp.flow.clone() * warp.flow.clone()).sum_dim(1); // [B, 1, H, W]
            let slow = speed2.lower_elem(a.min_flow * a.min_flow).float();
            (id + slow * OUT_OF_VIEW_ERROR).detach()
        } else {
            id
        };
        match depth_here.filter(|_| a.far_quantile > 0.0) {
            Some(d) => {
                // 1 on the `1 - q` fraction of the image's pixels with the largest depth.
                let far = -inlier_mask(d.clone(), 1.0 - a.far_quantile) + 1.0;
                (id + far * OUT_OF_VIEW_ERROR).detach()
            }
            None => id,
        }
    });
    let mask_dsc = automask.as_ref().is_some_and(|a| a.dsc);
    let needs_dd = (l.photo > 0.0 && l.aw > 0.0) || l.dsc > 0.0;
    let dd = needs_dd.then(|| {
        let d = depth_there.expect("the other frame's depth is needed by an active term");
        let sampled = bilinear_sample(d.clone(), warp.pixels.clone());
        match epsilon {
            DscEpsilon::ImageMean => {
                let scale = d.clone().mean_dims(&[1, 2, 3]);
                depth_diff_relative(warp.computed_depth.clone(), sampled, scale)
            }
            DscEpsilon::LocalMean => depth_diff_local(warp.computed_depth.clone(), sampled),
            DscEpsilon::Absolute => depth_diff(warp.computed_depth.clone(), sampled),
        }
    });
    let mut dsc_keep = None;
    let mut maps = DirectionMaps {
        reference,
        synthesized: None,
        photometric: None,
        occlusion: None,
        depth_diff: dd.clone(),
        adaptive_weights: None,
        valid: warp.valid.clone(),
        flow: warp.flow.clone(),
        computed_depth: warp.computed_depth.clone(),
    };
    let photo = (l.photo > 0.0).then(|| {
        let synth = bilinear_sample(there.clone(), warp.pixels.clone());
        let err = photometric_error(here.clone(), synth.clone());
        let mut weighted = err.clone();
        if l.occ > 0.0 {
            let other = other_warp.expect("the opposite warp is needed by the occlusion mask");
            let occ = occlusion_mask(
                warp.flow.clone(),
                bilinear_sample(other.flow.clone(), warp.pixels.clone()),
            );
            weighted = weighted * valid_weight(occ.clone(), l.occ);
            maps.occlusion = Some(occ);
        }
        if let (true, Some(dd)) = (l.aw > 0.0, dd.as_ref()) {
            let aw = adaptive_weights(dd.clone(), l.aw);
            weighted = weighted * aw.clone();
            maps.adaptive_weights = Some(aw);
        }
        if let (true, Some(id)) = (mask_dsc, identity.as_ref()) {
            // The auto-mask's keep test (warped error below the identity error), here for
            // the DSC ([`Automask::dsc`]).
            dsc_keep = Some(err.clone().lower(id.clone()).float().detach());
        }
        maps.synthesized = Some(synth);
        maps.photometric = Some(err.clone());
        PhotoPieces {
            weighted,
            raw: err,
            valid: warp.valid.clone(),
            identity: identity.clone(),
        }
    });
    let dsc = dd.as_ref().filter(|_| l.dsc > 0.0).map(|d| {
        // Auto-masked pixels count as zeros of a mean over every in-view pixel, as the
        // photometric term counts them as constants: a mean over the kept pixels alone
        // would scale the DSC's pull up as the mask grows.
        let d = match &dsc_keep {
            Some(keep) => d.clone() * keep.clone(),
            None => d.clone(),
        };
        masked_mean(d, warp.valid.clone()) * l.dsc
    });
    DirectionResult { photo, dsc, maps }
}

/// Bilinear resize (align_corners = false, as monodepth2 upsamples disparity).
/// `x`: `[B, C, H, W]`; returns `[B, C, h, w]`.
pub fn resize_bilinear<B: Backend>(x: Tensor<B, 4>, h: usize, w: usize) -> Tensor<B, 4> {
    let [_, _, xh, xw] = x.dims();
    if xh == h && xw == w {
        return x;
    }
    let mut opts = InterpolateOptions::new(InterpolateMode::Bilinear);
    opts.align_corners = false;
    interpolate(x, [h, w], opts)
}

/// Intrinsics `[B, 3, 3]` and their inverse after scaling the image by `(sy, sx)`:
/// `K' = S·K`, `K'^-1 = K^-1·S^-1` with `S = diag(sx, sy, 1)`.
pub fn scaled_intrinsics<B: Backend>(
    k: &Tensor<B, 3>,
    k_inv: &Tensor<B, 3>,
    sy: f64,
    sx: f64,
) -> (Tensor<B, 3>, Tensor<B, 3>) {
    let device = k.device();
    let rows = Tensor::<B, 3>::from_data(
        TensorData::new(vec![sx as f32, sy as f32, 1.0], [1, 3, 1]),
        (&device, k.dtype()),
    );
    let cols = Tensor::<B, 3>::from_data(
        TensorData::new(vec![1.0 / sx as f32, 1.0 / sy as f32, 1.0], [1, 1, 3]),
        (&device, k.dtype()),
    );
    (k.clone() * rows, k_inv.clone() * cols)
}
