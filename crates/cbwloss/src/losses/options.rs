//! The `[loss]` section of a run's configuration, one type: the configuration file reads it,
//! the loss holds it ([`super::CbwLoss::options`]), nothing copies it field by field.
//!
//! Options that belong together are one table whose presence turns them on (`[loss.automask]`);
//! mutually exclusive choices are one enum (`dsc_epsilon`). Everything beyond the paper is off
//! by default.

use serde::{Deserialize, Serialize};

use super::{LossWeights, Preset};

/// What the depth smoothness term (eq. 22) is computed on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SmoothnessOn {
    /// Depth divided by its per-image mean (the paper and SPEC §9.4; SC-SfMLearner).
    #[default]
    Depth,
    /// Disparity (1 / depth) divided by its per-image mean (monodepth2).
    Disparity,
}

impl std::str::FromStr for SmoothnessOn {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        match s {
            "depth" => Ok(SmoothnessOn::Depth),
            "disparity" => Ok(SmoothnessOn::Disparity),
            _ => Err(format!(
                "unknown smoothness target `{s}`; expected depth or disparity"
            )),
        }
    }
}

/// The units of the depth structure difference's ε (the DSC and the adaptive weights).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DscEpsilon {
    /// Absolute depth units (the paper).
    #[default]
    Absolute,
    /// Units of each image's mean depth: the term becomes scale-invariant, like the
    /// photometric ones ([`super::depth_structure::depth_diff_relative`]).
    ImageMean,
    /// Units of the two compared depths' own mean
    /// ([`super::depth_structure::depth_diff_local`]): the term becomes a function of the
    /// relative depth difference alone and stops pushing depth up where depths agree (the
    /// paper's absolute ε pushes hardest on the nearest depths, which compresses the depth
    /// range). Needs a scale gauge to hold the depth's scale.
    LocalMean,
}

/// Beyond the paper: monodepth2's auto-masking, `[loss.automask]` (present: on). Where the
/// unwarped reference already matches a pixel at least as well as the warped one (static
/// scenes, objects moving with the camera), the pixel contributes that identity error (no
/// gradient) instead of its warped error. With `min_reprojection` the test is monodepth2's:
/// the smallest warped error against the smallest identity error.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Automask {
    /// The training step from which the auto-mask applies (0: from the start). Before it the
    /// loss runs without the auto-mask (nor `dsc`), so CameraNet and the depth scale first
    /// learn from every pixel.
    pub from: usize,
    /// The training step at which the auto-mask stops applying (unset: never). From it on the
    /// loss runs without the auto-mask again, so far, barely moving scenery, which the
    /// auto-mask keeps out, gets its photometric signal back for the rest of the run
    /// (typically the low-learning-rate phase after `train.lr_decay_at`).
    pub until: Option<usize>,
    /// With `until`: from that step the auto-mask is not lifted whole, only from the pixels
    /// whose own depth is beyond this quantile of their image's depths (0: the whole mask is
    /// lifted). The far, barely moving scenery looks alike warped and unwarped, so the
    /// auto-mask drops it and its depth drifts near; objects that move with the camera, which
    /// the auto-mask is for, are predicted at moderate depths and stay masked. Per image, so
    /// it follows the depth's scale.
    pub release_quantile: f64,
    /// Pixels whose rigid flow (the camera flow of the predicted depth and pose) is below this
    /// many pixels are never auto-masked (0: off). Where the scene barely moves (far depths)
    /// the warped and the unwarped reference look alike and the auto-mask drops pixels the
    /// warp does explain, leaving their depth to the smoothness; the objects that move with
    /// the camera have a large rigid flow.
    pub min_flow: f64,
    /// A relative margin on the keep test (0: monodepth2's). A pixel is auto-masked only where
    /// its warped error exceeds `(1 + margin)` times the identity error, so pixels the warp
    /// explains about as well as the unwarped reference (far, barely moving scenery) keep
    /// their photometric signal, and pixels the identity explains clearly better (objects
    /// moving with the camera, a standing camera) stay masked.
    pub margin: f64,
    /// The pixels the auto-mask leaves out of a direction's photometric term are left out of
    /// its depth structure consistency too (beyond monodepth2, which has no such term): they
    /// count as zeros of the DSC's mean over the in-view pixels, as they count as constants in
    /// the photometric mean. Without it the DSC's ε keeps pushing their depth up with nothing
    /// to hold it, which ran the scale away (issue 15, Finding 2).
    pub dsc: bool,
}

/// Which of the auto-mask's phases a loss computes (the trainer picks it by step:
/// [`LossConfig::phase_at`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AutomaskPhase {
    /// The auto-mask applies (when `[loss.automask]` is present).
    #[default]
    Masked,
    /// Before `automask.from`, and from `automask.until` on without a release quantile: the
    /// same loss without the auto-mask (nor its hold on the DSC).
    Unmasked,
    /// From `automask.until` on with `automask.release_quantile` > 0: the auto-mask kept, but
    /// no longer on the pixels beyond that quantile of their image's depths.
    Released,
}

/// The loss's settings, `[loss]`: the paper's ablation row (or explicit weights) and every
/// choice beyond the paper (all off by default, as in the paper).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LossConfig {
    /// The paper's ablation row.
    pub preset: Preset,
    /// Explicit weights (all 14); when absent, the preset's. The resolved config always has them.
    pub weights: Option<LossWeights>,
    /// monodepth2's auto-masking, on when present ([`Automask`]).
    pub automask: Option<Automask>,
    /// Beyond the paper: monodepth2's per-pixel minimum over the references in the ref->tgt
    /// photometric term: each target pixel takes the reference whose photometric error is
    /// smallest there (with that reference's occlusion and adaptive weights), instead of one
    /// mean per reference. The term keeps the weight of the sum over references it replaces
    /// (N_ref times the mean of the minimum, so it equals the sum where the references agree);
    /// the other terms stay summed over references, as in the paper. The tgt->ref term lives
    /// on each reference's own grid and keeps its mean.
    pub min_reprojection: bool,
    /// What the depth smoothness is computed on: `depth` (the paper) or `disparity`
    /// (monodepth2).
    pub smoothness_on: SmoothnessOn,
    /// The units of the depth structure difference's ε: `absolute` (the paper), `image-mean`
    /// or `local-mean`.
    pub dsc_epsilon: DscEpsilon,
    /// Beyond the paper: every depth of a snippet divided by the target's mean depth before the
    /// loss (applied in [`crate::train::forward_loss`]): the loss stops depending on the
    /// depth's overall scale, a direction it is otherwise flat along but for the ε terms, so
    /// the scale can neither run away nor collapse onto the sigmoid's ends (Wang et al. 2018,
    /// "Learning depth from monocular videos using direct methods", normalise depth for the
    /// same reason).
    pub normalize_depth: bool,
    /// Beyond the paper: weight `w` of a scale gauge (0: off): `w · (mean ln ẑ)²` over the
    /// target's finest depth in the batch, which holds the geometric mean depth near 1. The
    /// photometric terms do not see the depth's overall scale (depth and CameraNet's
    /// translations can scale together), the DSC's absolute ε pushes it up, and without a
    /// counterweight (e.g. with the auto-mask, which drops the pixels that hold it) the scale
    /// runs to the depth range's far end. One number for the whole batch, so images keep their
    /// own depth ranges.
    pub scale_gauge: f64,
    /// Beyond the paper: the fraction of each image's in-view pixels with the largest
    /// (unweighted) photometric error that the photometric terms leave out (0: none). Pixels
    /// no rigid warp explains (moving objects, occlusions the flow check misses) are the
    /// largest errors; left out, their depth follows from the rest of the image instead of a
    /// wrong photometric signal.
    pub photo_outlier_fraction: f64,
}

impl Default for LossConfig {
    fn default() -> Self {
        Self {
            preset: Preset::Full,
            weights: None,
            automask: None,
            min_reprojection: false,
            smoothness_on: SmoothnessOn::Depth,
            dsc_epsilon: DscEpsilon::Absolute,
            normalize_depth: false,
            scale_gauge: 0.0,
            photo_outlier_fraction: 0.0,
        }
    }
}

impl LossConfig {
    /// The weights in force.
    pub fn resolved_weights(&self) -> LossWeights {
        self.weights.unwrap_or_else(|| self.preset.weights())
    }

    /// The auto-mask's phase at training step `step` (0-based): unmasked before
    /// `automask.from`; from `automask.until` on released (with a release quantile) or
    /// unmasked; masked in between. Without the auto-mask: [`AutomaskPhase::Masked`], which
    /// then masks nothing.
    pub fn phase_at(&self, step: usize) -> AutomaskPhase {
        let Some(a) = &self.automask else {
            return AutomaskPhase::Masked;
        };
        match a.until {
            Some(until) if step >= until && a.release_quantile > 0.0 => AutomaskPhase::Released,
            Some(until) if step >= until => AutomaskPhase::Unmasked,
            _ if step < a.from => AutomaskPhase::Unmasked,
            _ => AutomaskPhase::Masked,
        }
    }

    /// Checks every value; the message names the key.
    pub fn validate(&self) -> Result<(), String> {
        self.resolved_weights().validate()?;
        if let Some(a) = &self.automask {
            if let Some(until) = a.until {
                if until <= a.from {
                    return Err(format!(
                        "loss.automask.until = {until} is not after loss.automask.from = {}: \
                         the auto-mask would never apply",
                        a.from
                    ));
                }
            }
            let q = a.release_quantile;
            if !(q.is_finite() && (0.0..1.0).contains(&q)) {
                return Err(format!(
                    "loss.automask.release_quantile = {q}: must be a depth quantile in (0, 1), \
                     e.g. 0.5 for the image's median depth (0: off)"
                ));
            }
            if q > 0.0 && a.until.is_none() {
                return Err(format!(
                    "loss.automask.release_quantile = {q} is set without loss.automask.until: \
                     it says which pixels the auto-mask is lifted from at that step, so it \
                     needs one"
                ));
            }
            if !(a.min_flow.is_finite() && a.min_flow >= 0.0) {
                return Err(format!(
                    "loss.automask.min_flow = {}: must be a finite number of pixels >= 0 \
                     (0: off)",
                    a.min_flow
                ));
            }
            if !(a.margin.is_finite() && a.margin >= 0.0) {
                return Err(format!(
                    "loss.automask.margin = {}: must be a finite relative margin >= 0 \
                     (0: monodepth2's keep test)",
                    a.margin
                ));
            }
        }
        let gauge = self.scale_gauge;
        if !(gauge.is_finite() && gauge >= 0.0) {
            return Err(format!(
                "loss.scale_gauge = {gauge}: must be a finite weight >= 0 (0: off)"
            ));
        }
        let outliers = self.photo_outlier_fraction;
        if !(0.0..0.5).contains(&outliers) {
            return Err(format!(
                "loss.photo_outlier_fraction = {outliers}: must be in [0, 0.5) (0: off)"
            ));
        }
        Ok(())
    }
}
