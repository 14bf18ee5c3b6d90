//! Named recipes: TOML files shipped with the project (`crates/cbwloss/recipes/`), each a
//! layer of settings over the built-in defaults, chosen with `--recipe NAME|FILE` on `cbw
//! train`, `cbw demo` and `cbw ablate`. A recipe may name the one it is layered on
//! (`extends = "demo"`). Settings resolve as defaults < recipe chain < `--config FILE.toml` <
//! flags < `--set KEY=VALUE`; `cbw demo` and `cbw ablate` put the `demo` recipe under all of
//! them. A layer that sets `loss.preset` without `[loss.weights]` drops the weights of the
//! layers below it, so the preset's apply.

use std::path::Path;

use crate::{
    config::Config,
    data::datasets::DatasetKind,
    error::{CbwError, Result},
};

/// One shipped recipe.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Recipe {
    /// The name `--recipe` takes.
    pub name: &'static str,
    /// One line on what it is for.
    pub summary: &'static str,
    /// Its TOML text (the settings it changes, with a comment for each).
    pub toml: &'static str,
}

/// The shipped recipes.
pub const RECIPES: [Recipe; 5] = [
    Recipe {
        name: "paper",
        summary: "the paper's CbwLoss and training settings (the default of `cbw train` on the \
                  built-in world)",
        toml: include_str!("../recipes/paper.toml"),
    },
    Recipe {
        name: "real-video",
        summary: "the paper's loss + auto-mask after a 100-step warm-up + a frame stride from \
                  the motion (the default of `cbw train` on real data)",
        toml: include_str!("../recipes/real-video.toml"),
    },
    Recipe {
        name: "demo",
        summary: "the paper's loss on the demo's budget: 1200 steps at 64x160, lr 5e-4, the \
                  weight average (the base of `cbw demo` and `cbw ablate`)",
        toml: include_str!("../recipes/demo.toml"),
    },
    Recipe {
        name: "long-run",
        summary: "issue 15's 4000-step recipe on the demo's world (auto-mask 400-3000, \
                  min-reprojection, lr decay): AbsRel 0.196 where the prior scores 0.226",
        toml: include_str!("../recipes/long-run.toml"),
    },
    Recipe {
        name: "monodepth2-like",
        summary: "photometric + disparity smoothness, min-reprojection, auto-mask, no zoom, lr \
                  decay: monodepth2's loss on cbw's networks, for comparisons",
        toml: include_str!("../recipes/monodepth2-like.toml"),
    },
];

/// The key of a recipe file that names the recipe it is layered on (`extends = "demo"`): that
/// recipe's settings apply first, then this file's.
pub const EXTENDS_KEY: &str = "extends";

/// How many recipes one `extends` chain may hold (a longer one is taken for a cycle).
const MAX_CHAIN: usize = 8;

/// The recipe `cbw train` uses when none is named: `real-video` on real data (KITTI raw and
/// odometry, DDAD, your own frames: there the paper's recipe runs the depth to the cap on slow
/// driving in traffic; see the recipe's comments and research/issue40, Findings 1-6), `paper`
/// on the built-in world (where issue 15 measured it).
pub fn default_for(dataset: DatasetKind) -> &'static Recipe {
    match dataset {
        DatasetKind::Synthetic => &RECIPES[0],
        DatasetKind::KittiRaw
        | DatasetKind::KittiOdom
        | DatasetKind::Ddad
        | DatasetKind::Folder => &RECIPES[1],
    }
}

/// A shipped recipe by name.
pub fn find(name: &str) -> Option<&'static Recipe> {
    RECIPES.iter().find(|r| r.name == name)
}

/// The TOML text of `--recipe NAME|FILE`: a shipped recipe by name, else a TOML file. An
/// unknown name that is no file is an error listing the names.
pub fn load(name_or_file: &str) -> Result<(String, String)> {
    if let Some(r) = find(name_or_file) {
        return Ok((r.name.to_string(), r.toml.to_string()));
    }
    let path = Path::new(name_or_file);
    if path.is_file() {
        let text = std::fs::read_to_string(path).map_err(|e| CbwError::io(path, e))?;
        return Ok((path.display().to_string(), text));
    }
    let names: Vec<&str> = RECIPES.iter().map(|r| r.name).collect();
    Err(CbwError::Config {
        path: None,
        message: format!(
            "--recipe `{name_or_file}` is neither a recipe ({}) nor a TOML file",
            names.join(", ")
        ),
    })
}

/// One layer of a recipe chain: where it came from and its settings (without `extends`).
#[derive(Debug, Clone, PartialEq)]
pub struct Layer {
    /// The recipe's name or file.
    pub source: String,
    /// Its settings.
    pub table: toml::Table,
}

/// The layers of `--recipe NAME|FILE`, the base first: each recipe's `extends` (a shipped
/// recipe's name or a file) is loaded before it. A cycle, a chain longer than 8, a malformed
/// file or an `extends` that is not a string is an error naming the recipe.
pub fn chain(name_or_file: &str) -> Result<Vec<Layer>> {
    let mut layers = Vec::new();
    let mut next = Some(name_or_file.to_string());
    while let Some(name) = next.take() {
        let (source, text) = load(&name)?;
        let invalid = |message: String| CbwError::Config {
            path: Some(source.clone().into()),
            message,
        };
        if layers.iter().any(|l: &Layer| l.source == source) || layers.len() >= MAX_CHAIN {
            return Err(invalid(format!(
                "recipe `{source}` extends itself (through {})",
                layers
                    .iter()
                    .map(|l| l.source.as_str())
                    .collect::<Vec<_>>()
                    .join(" <- ")
            )));
        }
        let mut table: toml::Table = toml::from_str(&text).map_err(|e| invalid(e.to_string()))?;
        match table.remove(EXTENDS_KEY) {
            None => {}
            Some(toml::Value::String(base)) => next = Some(base),
            Some(v) => {
                return Err(invalid(format!(
                    "`{EXTENDS_KEY} = {v}`: expected the name of a recipe or a TOML file, as a \
                     string"
                )))
            }
        }
        layers.push(Layer { source, table });
    }
    layers.reverse();
    Ok(layers)
}

impl Config {
    /// This configuration with a TOML layer on top: every key the text sets replaces this
    /// configuration's value, tables merge key by key (so a layer that sets `loss.automask.from`
    /// keeps the other `[loss]` keys; keys of earlier versions are read as today's). Unknown keys are an error naming the key and `source`.
    pub fn with_toml_layer(&self, text: &str, source: &str) -> Result<Config> {
        let layer: toml::Table = toml::from_str(text).map_err(|e| CbwError::Config {
            path: Some(source.into()),
            message: e.to_string(),
        })?;
        self.with_table_layer(layer, source)
    }

    /// This configuration with `--recipe NAME|FILE` on top: the layers of its [`chain`], the
    /// base first.
    pub fn with_recipe(&self, name_or_file: &str) -> Result<Config> {
        chain(name_or_file)?
            .into_iter()
            .try_fold(self.clone(), |c, l| c.with_table_layer(l.table, &l.source))
    }

    /// [`Self::with_toml_layer`] for a parsed layer.
    pub fn with_table_layer(&self, layer: toml::Table, source: &str) -> Result<Config> {
        let invalid = |message: String| CbwError::Config {
            path: Some(source.into()),
            message,
        };
        let mut root = toml::Value::try_from(self)
            .map_err(|e| invalid(format!("cannot represent the configuration: {e}")))?;
        let mut layer = layer;
        Config::upgrade_layer(&mut layer).map_err(invalid)?;
        let sets_preset_only = layer
            .get("loss")
            .and_then(|l| l.as_table())
            .is_some_and(|l| l.contains_key("preset") && !l.contains_key("weights"));
        if sets_preset_only {
            if let Some(loss) = root.get_mut("loss").and_then(|l| l.as_table_mut()) {
                loss.remove("weights");
            }
        }
        crate::config::merge_toml(&mut root, layer);
        let text = toml::to_string(&root).map_err(|e| invalid(e.to_string()))?;
        Config::from_toml_str(&text).map_err(invalid)
    }
}
