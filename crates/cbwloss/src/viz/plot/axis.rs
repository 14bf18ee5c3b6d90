//! Axes: ranges with nice ticks (steps of 1, 2 or 5 times a power of ten), and how ticks and
//! values are written.

/// One axis: its label (with the unit), its range and the ticks drawn on it.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    /// The label, e.g. `"step"` or `"ATE (m)"`.
    pub label: String,
    /// The low end.
    pub lo: f64,
    /// The high end.
    pub hi: f64,
    /// The ticks (with numbers and grid lines): multiples of `tick_step` within `lo..=hi`.
    pub ticks: Vec<f64>,
    /// The distance between ticks (1, 2 or 5 × 10^k).
    pub tick_step: f64,
}

impl Axis {
    /// `lo..=hi` with at most `max_ticks` ticks 1, 2 or 5 × 10^k apart (at least 1 apart where
    /// `integer`). An empty or reversed range is widened around its value.
    pub fn new(label: &str, lo: f64, hi: f64, max_ticks: usize, integer: bool) -> Axis {
        let (mut lo, mut hi) = if lo.is_finite() && hi.is_finite() {
            (lo.min(hi), lo.max(hi))
        } else {
            (0.0, 1.0)
        };
        if hi - lo <= 1e-12 * lo.abs().max(hi.abs()).max(1e-300) {
            let d = if integer || lo == 0.0 {
                1.0
            } else {
                lo.abs() * 0.1
            };
            lo -= d;
            hi += d;
        }
        let mut tick_step = nice_step(hi - lo, max_ticks.max(2), integer);
        let mut ticks = ticks_of(lo, hi, tick_step);
        // At least two numbers on an axis: a finer step while there are fewer.
        while ticks.len() < 2 && !(integer && tick_step <= 1.0) {
            tick_step = finer(tick_step);
            ticks = ticks_of(lo, hi, tick_step);
        }
        Axis {
            label: label.to_string(),
            lo,
            hi,
            ticks,
            tick_step,
        }
    }

    /// An axis over `values` (non-finite ones ignored) with `pad` of the span added on each
    /// side; `floor`: the low end never below it (e.g. 0 for values that cannot be negative).
    pub fn fit(
        label: &str,
        values: impl IntoIterator<Item = f64>,
        pad: f64,
        floor: Option<f64>,
        max_ticks: usize,
        integer: bool,
    ) -> Axis {
        let (lo, hi) = values
            .into_iter()
            .filter(|v| v.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(v), b.max(v))
            });
        if !(lo.is_finite() && hi.is_finite()) {
            return Axis::new(
                label,
                floor.unwrap_or(0.0),
                floor.unwrap_or(0.0) + 1.0,
                max_ticks,
                integer,
            );
        }
        let span = hi - lo;
        let (mut a, b) = (lo - pad * span, hi + pad * span);
        if let Some(f) = floor {
            a = a.max(f.min(lo));
        }
        Axis::new(label, a, b, max_ticks, integer)
    }

    /// The numbers written at the ticks.
    pub fn tick_labels(&self) -> Vec<String> {
        self.ticks
            .iter()
            .map(|v| format_tick(*v, self.tick_step))
            .collect()
    }
}

/// The multiples of `step` within `lo..=hi`.
pub(super) fn ticks_of(lo: f64, hi: f64, step: f64) -> Vec<f64> {
    let first = (lo / step - 1e-9).ceil() as i64;
    let last = (hi / step + 1e-9).floor() as i64;
    (first..=last).map(|k| k as f64 * step + 0.0).collect()
}

/// The next smaller 1, 2 or 5 × 10^k step.
pub(super) fn finer(step: f64) -> f64 {
    let mag = 10f64.powf(step.log10().floor());
    let m = (step / mag).round();
    if m >= 5.0 {
        2.0 * mag
    } else if m >= 2.0 {
        mag
    } else {
        0.5 * mag
    }
}

/// The smallest 1, 2 or 5 × 10^k step that puts at most `max_ticks` ticks into `span`.
pub(super) fn nice_step(span: f64, max_ticks: usize, integer: bool) -> f64 {
    let raw = span / (max_ticks - 1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw * (1.0 - 1e-9))
        .unwrap_or(10.0 * mag);
    if integer {
        step.max(1.0)
    } else {
        step
    }
}

/// A tick's number with as many decimals as the tick step needs (`0.05` -> 2); steps below
/// 0.001 in scientific notation (`2e-4`, `1.5e-4`).
pub fn format_tick(v: f64, step: f64) -> String {
    let v = if v.abs() < step * 1e-6 { 0.0 } else { v };
    let decimals = |step: f64| {
        (0..=9)
            .find(|&d| {
                let s = step * 10f64.powi(d);
                (s - s.round()).abs() < 1e-6 * s.max(1.0)
            })
            .unwrap_or(9) as usize
    };
    if step < 1e-3 && v != 0.0 {
        let exp = v.abs().log10().floor() as i32;
        let mantissa = v / 10f64.powi(exp);
        let d = decimals(step / 10f64.powi(exp));
        return format!("{mantissa:.d$}e{exp}");
    }
    format!("{:.*}", decimals(step), v)
}

/// A short number for a label: 3 significant digits (`0.0213`, `1.25`, `312`).
pub fn format_value(v: f64) -> String {
    if !v.is_finite() {
        return "–".into();
    }
    if v == 0.0 {
        return "0".into();
    }
    let mag = v.abs().log10().floor() as i32;
    if !(-4..6).contains(&mag) {
        return format!("{v:.2e}");
    }
    let d = (2 - mag).max(0) as usize;
    let s = format!("{v:.d$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}
