//! Pose evaluation: the 5-frame snippet ATE of SfMLearner (Zhou et al. 2017, `compute_ate`):
//! both trajectories expressed relative to the snippet's first frame (so their first positions
//! coincide), the prediction scaled by the closed-form least-squares factor
//! `s = Σ gt·pred / Σ pred·pred`, and `ATE = sqrt(Σ ‖gt - s·pred‖²) / N` over the N frames.

use crate::geometry::Se3;

/// Camera positions of a snippet relative to its first frame, from camera-to-world poses.
pub fn positions_relative_to_first(camera_to_world: &[Se3]) -> Vec<[f64; 3]> {
    let Some(first) = camera_to_world.first() else {
        return Vec::new();
    };
    let inv = first.inverse();
    camera_to_world.iter().map(|p| inv.compose(p).t).collect()
}

/// SfMLearner's snippet ATE between ground-truth and predicted positions (same length, both
/// relative to the first frame). Returns `None` for fewer than two frames.
pub fn snippet_ate(gt: &[[f64; 3]], pred: &[[f64; 3]]) -> Option<f64> {
    if gt.len() != pred.len() || gt.len() < 2 {
        return None;
    }
    // Align the first frames (already both at the origin when relative to the first frame).
    let off = [0, 1, 2].map(|k| gt[0][k] - pred[0][k]);
    let pred: Vec<[f64; 3]> = pred
        .iter()
        .map(|p| [0, 1, 2].map(|k| p[k] + off[k]))
        .collect();
    let dot: f64 = gt
        .iter()
        .zip(&pred)
        .map(|(g, p)| g[0] * p[0] + g[1] * p[1] + g[2] * p[2])
        .sum();
    let norm: f64 = pred
        .iter()
        .map(|p| p[0] * p[0] + p[1] * p[1] + p[2] * p[2])
        .sum();
    let scale = if norm > 0.0 { dot / norm } else { 0.0 };
    let sq: f64 = gt
        .iter()
        .zip(&pred)
        .map(|(g, p)| (0..3).map(|k| (g[k] - scale * p[k]).powi(2)).sum::<f64>())
        .sum();
    Some(sq.sqrt() / gt.len() as f64)
}

/// Chains relative motions into camera-to-first-frame poses: `steps[i]` is `T_{i -> i+1}`
/// (maps points of frame i into frame i+1); returns N+1 poses, the first the identity.
pub fn chain_steps(steps: &[Se3]) -> Vec<Se3> {
    let mut out = vec![Se3::identity()];
    for s in steps {
        let last = *out.last().unwrap_or(&Se3::identity());
        out.push(last.compose(&s.inverse()));
    }
    out
}

/// The relative motions `T_{i -> i+1}` (maps points of frame i into frame i+1) of a
/// camera-to-world trajectory: the inverse of [`chain_steps`] up to the first pose.
pub fn steps_of(camera_to_world: &[Se3]) -> Vec<Se3> {
    camera_to_world
        .windows(2)
        .map(|w| w[1].inverse().compose(&w[0]))
        .collect()
}

/// Mean and standard deviation of a list of values.
pub fn mean_std(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let std = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
    (mean, std)
}
