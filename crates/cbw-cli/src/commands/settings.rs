//! The settings flags every training command shares (`train`, `demo`, `ablate`): the recipe,
//! the TOML file, `--set KEY=VALUE`, and the few everyday settings, each flag named as its key.
//! Every other setting is reached by its key through `--recipe`, `--config` or `--set`.

use std::path::PathBuf;

use anyhow::{Context, Result};
use cbwloss::{config::Config, losses::Preset};

use super::parse_size;

/// How a training command's configuration is built, shared by `train`, `demo` and `ablate`.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct SettingsArgs {
    /// A recipe (`cbw recipes` lists them, `cbw recipes --show NAME` prints one) or a TOML
    /// file of one: a layer of settings over the defaults, under --config and the flags.
    #[arg(long, value_name = "NAME|FILE")]
    pub recipe: Option<String>,
    /// A TOML file of settings over the recipe (keys as in RUN/config.toml; an unknown key is
    /// an error naming it).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Set any key (repeatable), after everything else: `--set loss.automask.from=100 --set
    /// train.weight_average=0.99`. Keys as in RUN/config.toml; `--set loss.weights.dsc_tgt=0.2`
    /// changes one weight of the preset.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// `loss.preset`: the paper's ablation row (`cbw presets` lists them).
    #[arg(long)]
    pub preset: Option<Preset>,
    /// `data.height` x `data.width`, HxW in multiples of 32 (frames of another size are
    /// resized to it).
    #[arg(long, value_parser = parse_size, value_name = "HxW")]
    pub size: Option<(usize, usize)>,
    /// `train.max_steps`: stop after this many optimisation steps in total.
    #[arg(long, visible_alias = "steps", value_name = "N")]
    pub max_steps: Option<usize>,
    /// `train.batch_size`: snippets per batch.
    #[arg(long, value_name = "N")]
    pub batch_size: Option<usize>,
    /// `train.learning_rate`: AdamW's learning rate.
    #[arg(long, visible_alias = "lr", value_name = "LR")]
    pub learning_rate: Option<f64>,
    /// `train.seed`: the seed of the initialisation and the data order.
    #[arg(long)]
    pub seed: Option<u64>,
}

impl SettingsArgs {
    /// Whether any of these flags was given.
    pub fn any(&self) -> bool {
        self.recipe.is_some()
            || self.config.is_some()
            || !self.set.is_empty()
            || self.preset.is_some()
            || self.size.is_some()
            || self.max_steps.is_some()
            || self.batch_size.is_some()
            || self.learning_rate.is_some()
            || self.seed.is_some()
    }

    /// The configuration: the defaults, then the `base` recipes (the demo's budget under the
    /// demo), then `--recipe` (or, without it, the recipe `default_recipe` names for the
    /// configuration that the file and the flags give), then `--config`, then the command's
    /// own flags (`own`) and the everyday flags, then `--set`.
    pub fn build(
        &self,
        base: &[&str],
        default_recipe: impl FnOnce(&Config) -> Option<&'static str>,
        own: impl Fn(Config) -> Result<Config>,
    ) -> Result<Config> {
        let mut under = Config::default();
        for name in base {
            under = under.with_recipe(name)?;
        }
        let recipe = match &self.recipe {
            Some(r) => Some(r.clone()),
            None => default_recipe(&self.over(under.clone(), &own)?).map(String::from),
        };
        if let Some(r) = &recipe {
            tracing::info!("recipe `{r}` (`cbw recipes --show NAME` prints one)");
            under = under.with_recipe(r)?;
        }
        self.over(under, &own)
    }

    /// `base`, then `--config`, the command's flags, the everyday flags and `--set`.
    fn over(&self, base: Config, own: &impl Fn(Config) -> Result<Config>) -> Result<Config> {
        let c = match &self.config {
            Some(p) => {
                let text = std::fs::read_to_string(p)
                    .with_context(|| format!("reading {}", p.display()))?;
                base.with_toml_layer(&text, &p.display().to_string())?
            }
            None => base,
        };
        let mut c = own(c)?;
        if let Some(v) = self.preset {
            c.loss.preset = v;
            c.loss.weights = None;
        }
        if let Some((h, w)) = self.size {
            (c.data.height, c.data.width) = (h, w);
        }
        if let Some(v) = self.max_steps {
            c.train.max_steps = Some(v);
        }
        if let Some(v) = self.batch_size {
            c.train.batch_size = v;
        }
        if let Some(v) = self.learning_rate {
            c.train.learning_rate = v;
        }
        if let Some(v) = self.seed {
            c.train.seed = v;
        }
        for assignment in &self.set {
            c = c.with_set(assignment)?;
        }
        Ok(c)
    }
}
