//! Named recipes: TOML files shipped with the project (`crates/cbwloss/recipes/`), each a
//! layer of settings over the built-in defaults, chosen with `cbw train --recipe NAME|FILE`.
//! Settings resolve as defaults < recipe < `--config FILE.toml` < flags < `--set KEY=VALUE`.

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
pub const RECIPES: [Recipe; 2] = [
    Recipe {
        name: "paper",
        summary: "the paper's CbwLoss and training settings (the default on the built-in world \
                  and on kitti-odom)",
        toml: include_str!("../recipes/paper.toml"),
    },
    Recipe {
        name: "real-video",
        summary: "the paper's loss + auto-mask + a frame stride from the motion (the default on \
                  kitti-raw, ddad and folder)",
        toml: include_str!("../recipes/real-video.toml"),
    },
];

/// The recipe `cbw train` uses when none is named: `real-video` on KITTI raw, DDAD and your
/// own frames (where the paper's recipe runs the depth to the cap on slow driving in traffic;
/// see the recipe's comments), `paper` on the built-in world and on KITTI odometry (recorded
/// at driving speed; there the auto-mask from step 0 sent CameraNet's 5-frame ATE to 1.0-1.3
/// where the paper's recipe scores 0.016-0.072: research/issue40, Finding 5).
pub fn default_for(dataset: DatasetKind) -> &'static Recipe {
    match dataset {
        DatasetKind::Synthetic | DatasetKind::KittiOdom => &RECIPES[0],
        DatasetKind::KittiRaw | DatasetKind::Ddad | DatasetKind::Folder => &RECIPES[1],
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

impl Config {
    /// This configuration with a TOML layer on top: every key the text sets replaces this
    /// configuration's value, tables merge key by key (so a layer that sets `loss.automask`
    /// keeps the other `[loss]` keys). Unknown keys are an error naming the key and `source`.
    pub fn with_toml_layer(&self, text: &str, source: &str) -> Result<Config> {
        let invalid = |message: String| CbwError::Config {
            path: Some(source.into()),
            message,
        };
        let layer: toml::Table = toml::from_str(text).map_err(|e| invalid(e.to_string()))?;
        let mut root = toml::Value::try_from(self)
            .map_err(|e| invalid(format!("cannot represent the configuration: {e}")))?;
        fn merge(into: &mut toml::Value, from: toml::Table) {
            let Some(table) = into.as_table_mut() else {
                *into = toml::Value::Table(from);
                return;
            };
            for (k, v) in from {
                match (table.get_mut(&k), v) {
                    (Some(existing @ toml::Value::Table(_)), toml::Value::Table(t)) => {
                        merge(existing, t)
                    }
                    (_, v) => {
                        table.insert(k, v);
                    }
                }
            }
        }
        merge(&mut root, layer);
        let text = toml::to_string(&root).map_err(|e| invalid(e.to_string()))?;
        Config::from_toml_str(&text).map_err(invalid)
    }
}
