use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use cbwloss::{demo::DemoReport, losses::Preset};

use super::demo::{run_one, WorldAndBudget};

/// Train several of the paper's presets on the same world with the same budget and seed, and
/// print the ablation table side by side (depth metrics, the moving-object subset, ATE).
/// Each preset's run (report, pictures, checkpoints) goes to OUT/PRESET; the table to
/// OUT/ablation.md and OUT/ablation.json.
#[derive(clap::Args)]
pub struct AblateArgs {
    /// Comma-separated preset names (see `cbw presets`).
    #[arg(long, value_delimiter = ',', default_value = "baseline,full")]
    presets: Vec<Preset>,
    /// Folder of the runs and the table.
    #[arg(long, default_value = "runs/ablate")]
    out: PathBuf,
    #[command(flatten)]
    common: WorldAndBudget,
}

pub fn run(args: AblateArgs) -> Result<()> {
    if args.presets.is_empty() {
        bail!("--presets: name at least one preset");
    }
    if args.common.settings.preset.is_some() {
        bail!("--preset names one preset; `cbw ablate` trains each of --presets");
    }
    super::train::install_ctrlc()?;
    let mut rows = Vec::new();
    for preset in &args.presets {
        tracing::info!("preset {preset}: {}", preset.paper_label());
        let opts = args
            .common
            .options(Some(*preset), args.out.join(preset.name()), 2)?;
        let Some(report) = run_one(&opts)? else {
            return Err(super::Interrupted {
                resume_with: "cbw ablate with the same flags".into(),
            }
            .into());
        };
        rows.push((*preset, report));
    }
    let md = table(&rows);
    println!("{md}");
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    cbwloss::io::write_atomic(&args.out.join("ablation.md"), md.as_bytes())?;
    let json: Vec<_> = rows
        .iter()
        .map(
            |(p, r)| serde_json::json!({"preset": p.name(), "label": p.paper_label(), "report": r}),
        )
        .collect();
    cbwloss::io::write_atomic(
        &args.out.join("ablation.json"),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    Ok(())
}

fn table(rows: &[(Preset, DemoReport)]) -> String {
    let mut md = String::from(
        "| preset | AbsRel | SqRel | RMSE | RMSElog | δ<1.25 | AbsRel (moving) | δ<1.25 (moving) | ATE 5-frame |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    let f = |v: Option<f64>, d: usize| v.map(|x| format!("{x:.d$}")).unwrap_or_else(|| "–".into());
    for (p, r) in rows {
        let a = r.depth.all;
        let m = r.depth.moving;
        md.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {:.4} ± {:.4} |\n",
            p.paper_label(),
            f(a.map(|x| x.abs_rel), 4),
            f(a.map(|x| x.sq_rel), 4),
            f(a.map(|x| x.rmse), 3),
            f(a.map(|x| x.rmse_log), 4),
            f(a.map(|x| x.a1), 4),
            f(m.map(|x| x.abs_rel), 4),
            f(m.map(|x| x.a1), 4),
            r.ate.mean,
            r.ate.std
        ));
    }
    if let Some((_, r)) = rows.first() {
        md.push_str(&format!(
            "\nSame world, budget and seed for every row: {} steps, batch {}, {}x{}. Non-learned references: per-pixel mean prior AbsRel {}, mean-odometry ATE {:.4}.\n",
            r.steps,
            r.config.train.batch_size,
            r.config.data.height,
            r.config.data.width,
            f(r.depth_prior.all.map(|x| x.abs_rel), 4),
            r.ate_mean_odometry.mean
        ));
    }
    md
}
