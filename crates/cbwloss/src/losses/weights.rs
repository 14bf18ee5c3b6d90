//! The loss weights λ and the paper's ten ablation presets ("Parameter Settings" table,
//! SPEC §6, verbatim).

use serde::{Deserialize, Serialize};

/// The 14 loss weights of the paper's table, in its column order. A weight of 0 skips the
/// computation of its term.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LossWeights {
    /// λp_tgt: photometric loss on the target grid (ref->tgt).
    pub photo_tgt: f64,
    /// λp_ref: photometric loss on the reference grid (tgt->ref).
    pub photo_ref: f64,
    /// λocc_tgt: occlusion mask strength for ref->tgt.
    pub occ_tgt: f64,
    /// λocc_ref: occlusion mask strength for tgt->ref.
    pub occ_ref: f64,
    /// λaw_tgt: adaptive-weight strength for ref->tgt.
    pub aw_tgt: f64,
    /// λaw_ref: adaptive-weight strength for tgt->ref.
    pub aw_ref: f64,
    /// λdsc_tgt: depth structure consistency, ref->tgt.
    pub dsc_tgt: f64,
    /// λdsc_ref: depth structure consistency, tgt->ref.
    pub dsc_ref: f64,
    /// λfeat_tgt: feature perception, ref->tgt.
    pub feat_tgt: f64,
    /// λfeat_ref: feature perception, tgt->ref.
    pub feat_ref: f64,
    /// λd_tgt: depth smoothness of the target.
    pub smooth_depth_tgt: f64,
    /// λd_ref: depth smoothness of the references.
    pub smooth_depth_ref: f64,
    /// λf_tgt: feature smoothness of the target.
    pub smooth_feat_tgt: f64,
    /// λf_ref: feature smoothness of the references.
    pub smooth_feat_ref: f64,
}

impl LossWeights {
    /// From the 14 numbers in the paper's column order.
    pub const fn from_row(r: [f64; 14]) -> Self {
        Self {
            photo_tgt: r[0],
            photo_ref: r[1],
            occ_tgt: r[2],
            occ_ref: r[3],
            aw_tgt: r[4],
            aw_ref: r[5],
            dsc_tgt: r[6],
            dsc_ref: r[7],
            feat_tgt: r[8],
            feat_ref: r[9],
            smooth_depth_tgt: r[10],
            smooth_depth_ref: r[11],
            smooth_feat_tgt: r[12],
            smooth_feat_ref: r[13],
        }
    }

    /// The 14 numbers in the paper's column order.
    pub fn to_row(&self) -> [f64; 14] {
        [
            self.photo_tgt,
            self.photo_ref,
            self.occ_tgt,
            self.occ_ref,
            self.aw_tgt,
            self.aw_ref,
            self.dsc_tgt,
            self.dsc_ref,
            self.feat_tgt,
            self.feat_ref,
            self.smooth_depth_tgt,
            self.smooth_depth_ref,
            self.smooth_feat_tgt,
            self.smooth_feat_ref,
        ]
    }

    /// The keys of `[loss.weights]` in the paper's column order.
    pub const KEYS: [&'static str; 14] = [
        "photo_tgt",
        "photo_ref",
        "occ_tgt",
        "occ_ref",
        "aw_tgt",
        "aw_ref",
        "dsc_tgt",
        "dsc_ref",
        "feat_tgt",
        "feat_ref",
        "smooth_depth_tgt",
        "smooth_depth_ref",
        "smooth_feat_tgt",
        "smooth_feat_ref",
    ];

    /// Column headers in the paper's order.
    pub const COLUMNS: [&'static str; 14] = [
        "p_t", "p_r", "occ_t", "occ_r", "aw_t", "aw_r", "dsc_t", "dsc_r", "feat_t", "feat_r",
        "d_t", "d_r", "f_t", "f_r",
    ];

    /// True when DepthNet must also run on the reference frames (their depth or features
    /// enter an active term).
    pub fn needs_reference_depth(&self) -> bool {
        let photo_t = self.photo_tgt > 0.0;
        (photo_t && (self.occ_tgt > 0.0 || self.aw_tgt > 0.0))
            || self.dsc_tgt > 0.0
            || self.photo_ref > 0.0
            || self.dsc_ref > 0.0
            || self.feat_tgt > 0.0
            || self.feat_ref > 0.0
            || self.smooth_depth_ref > 0.0
            || self.smooth_feat_ref > 0.0
    }

    /// An error when any weight is negative or not finite, or when no term warps a frame
    /// (then CameraNet gets no gradient, and with every weight 0 nothing trains at all).
    pub fn validate(&self) -> Result<(), String> {
        for (key, v) in Self::KEYS.iter().zip(self.to_row()) {
            if !v.is_finite() || v < 0.0 {
                return Err(format!("loss.weights.{key} = {v} must be finite and >= 0"));
            }
        }
        let warping = [
            self.photo_tgt,
            self.photo_ref,
            self.dsc_tgt,
            self.dsc_ref,
            self.feat_tgt,
            self.feat_ref,
        ];
        if warping.iter().all(|w| *w == 0.0) {
            return Err(
                "loss.weights: photo_tgt, photo_ref, dsc_tgt, dsc_ref, feat_tgt and \
                 feat_ref are all 0, so no term warps a frame: CameraNet would get no gradient \
                 (and with every weight 0 nothing trains). Give at least one of them a weight \
                 > 0, e.g. photo_tgt = 1"
                    .into(),
            );
        }
        Ok(())
    }
}

/// The paper's ablation rows by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// Baseline: unidirectional photometric loss + target depth smoothness.
    Baseline,
    /// Lp^bi: bidirectional photometric loss.
    LpBi,
    /// Lp + Mocc.
    LpMocc,
    /// Lp^bi + Mocc^bi.
    LpMoccBi,
    /// Lp + Mocc + Ldsc.
    LpMoccDsc,
    /// bi + Ldsc^bi.
    LpMoccDscBi,
    /// Lp + Mocc + Ldsc + Waw.
    LpMoccDscWaw,
    /// bi + Waw^bi.
    LpMoccDscWawBi,
    /// Lp + Mocc + Ldsc + Waw + Lfeat.
    LpMoccDscWawFeat,
    /// The full CbwLoss (bi + Lfeat^bi), the default.
    #[default]
    Full,
}

impl Preset {
    /// All presets in the paper's table order.
    pub const ALL: [Preset; 10] = [
        Preset::Baseline,
        Preset::LpBi,
        Preset::LpMocc,
        Preset::LpMoccBi,
        Preset::LpMoccDsc,
        Preset::LpMoccDscBi,
        Preset::LpMoccDscWaw,
        Preset::LpMoccDscWawBi,
        Preset::LpMoccDscWawFeat,
        Preset::Full,
    ];

    /// The command-line name (`--preset NAME`).
    pub fn name(&self) -> &'static str {
        match self {
            Preset::Baseline => "baseline",
            Preset::LpBi => "lp-bi",
            Preset::LpMocc => "lp-mocc",
            Preset::LpMoccBi => "lp-mocc-bi",
            Preset::LpMoccDsc => "lp-mocc-dsc",
            Preset::LpMoccDscBi => "lp-mocc-dsc-bi",
            Preset::LpMoccDscWaw => "lp-mocc-dsc-waw",
            Preset::LpMoccDscWawBi => "lp-mocc-dsc-waw-bi",
            Preset::LpMoccDscWawFeat => "lp-mocc-dsc-waw-feat",
            Preset::Full => "full",
        }
    }

    /// The row label as the paper prints it.
    pub fn paper_label(&self) -> &'static str {
        match self {
            Preset::Baseline => "Baseline",
            Preset::LpBi => "Lp^bi",
            Preset::LpMocc => "Lp + Mocc",
            Preset::LpMoccBi => "Lp^bi + Mocc^bi",
            Preset::LpMoccDsc => "Lp + Mocc + Ldsc",
            Preset::LpMoccDscBi => "bi + Ldsc^bi",
            Preset::LpMoccDscWaw => "Lp + Mocc + Ldsc + Waw",
            Preset::LpMoccDscWawBi => "bi + Waw^bi",
            Preset::LpMoccDscWawFeat => "Lp + Mocc + Ldsc + Waw + Lfeat",
            Preset::Full => "full CbwLoss (bi + Lfeat^bi)",
        }
    }

    /// Looks a preset up by its command-line name.
    pub fn from_name(name: &str) -> Option<Preset> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }

    /// The preset's weights (the paper's table, verbatim; row 7's λd_ref = 0.01 as printed).
    pub fn weights(&self) -> LossWeights {
        #[rustfmt::skip]
        let row = match self {
            //                        p_t  p_r  oc_t oc_r aw_t aw_r ds_t ds_r ft_t  ft_r  d_t   d_r   f_t    f_r
            Preset::Baseline =>         [1., 0., 0., 0., 0., 0., 0.,  0.,  0.,   0.,   0.01, 0.,   0.,    0.],
            Preset::LpBi =>             [1., 1., 0., 0., 0., 0., 0.,  0.,  0.,   0.,   0.01, 0.01, 0.,    0.],
            Preset::LpMocc =>           [1., 0., 1., 0., 0., 0., 0.,  0.,  0.,   0.,   0.01, 0.,   0.,    0.],
            Preset::LpMoccBi =>         [1., 1., 1., 1., 0., 0., 0.,  0.,  0.,   0.,   0.01, 0.01, 0.,    0.],
            Preset::LpMoccDsc =>        [1., 0., 1., 0., 0., 0., 0.5, 0.,  0.,   0.,   0.01, 0.,   0.,    0.],
            Preset::LpMoccDscBi =>      [1., 1., 1., 1., 0., 0., 0.5, 0.5, 0.,   0.,   0.01, 0.01, 0.,    0.],
            Preset::LpMoccDscWaw =>     [1., 0., 1., 0., 1., 0., 0.5, 0.,  0.,   0.,   0.01, 0.01, 0.,    0.],
            Preset::LpMoccDscWawBi =>   [1., 1., 1., 1., 1., 1., 0.5, 0.5, 0.,   0.,   0.01, 0.01, 0.,    0.],
            Preset::LpMoccDscWawFeat => [1., 0., 1., 0., 1., 0., 0.5, 0.,  0.05, 0.,   0.01, 0.,   0.001, 0.],
            Preset::Full =>             [1., 1., 1., 1., 1., 1., 0.5, 0.5, 0.05, 0.05, 0.01, 0.01, 0.001, 0.001],
        };
        LossWeights::from_row(row)
    }
}

impl std::fmt::Display for Preset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Preset {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Preset::from_name(s).ok_or_else(|| {
            let names: Vec<_> = Preset::ALL.iter().map(|p| p.name()).collect();
            format!(
                "unknown preset `{s}`; expected one of: {}",
                names.join(", ")
            )
        })
    }
}
