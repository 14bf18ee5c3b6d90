//! `cbw recipes`: the shipped recipes, one line each, or one recipe's TOML.

use anyhow::{bail, Result};
use cbwloss::recipes::{find, RECIPES};

/// List the shipped recipes (`cbw train --recipe NAME`), or print one.
#[derive(clap::Args)]
pub struct RecipesArgs {
    /// Print this recipe's TOML (what it sets, with a comment for each setting).
    #[arg(long, value_name = "NAME")]
    show: Option<String>,
}

pub fn run(args: RecipesArgs) -> Result<()> {
    if let Some(name) = &args.show {
        let Some(r) = find(name) else {
            let names: Vec<&str> = RECIPES.iter().map(|r| r.name).collect();
            bail!("no recipe `{name}` (recipes: {})", names.join(", "));
        };
        print!("{}", r.toml);
        return Ok(());
    }
    for r in &RECIPES {
        println!("{:<12} {}", r.name, r.summary);
    }
    Ok(())
}
