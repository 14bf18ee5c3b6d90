use anyhow::Result;
use cbwloss::losses::{LossWeights, Preset};

/// Print the loss-weight presets.
#[derive(clap::Args)]
pub struct PresetsArgs {
    /// Print as JSON instead of a table.
    #[arg(long)]
    json: bool,
}

pub fn run(args: PresetsArgs) -> Result<()> {
    if args.json {
        let rows: Vec<_> = Preset::ALL
            .iter()
            .map(|p| serde_json::json!({"name": p.name(), "label": p.paper_label(), "weights": p.weights()}))
            .collect();
        println!("{}", serde_json::to_string_pretty(&rows)?);
        return Ok(());
    }
    let mut header = format!("{:<22}", "preset");
    for c in LossWeights::COLUMNS {
        header.push_str(&format!(" {c:>6}"));
    }
    println!("{header}  row of the paper's table");
    for p in Preset::ALL {
        let mut line = format!("{:<22}", p.name());
        for v in p.weights().to_row() {
            line.push_str(&format!(" {:>6}", format_weight(v)));
        }
        println!("{line}  {}", p.paper_label());
    }
    Ok(())
}

fn format_weight(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else {
        format!("{v}")
    }
}
