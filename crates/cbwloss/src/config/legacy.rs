//! Reading the flat `[loss]` keys of configurations written before `[loss.automask]` and
//! `loss.dsc_epsilon` existed (run directories, recipes and `--set` lines of earlier versions),
//! so that old runs still resume, evaluate and export.
//!
//! | old key | today |
//! |---|---|
//! | `automask = true` / `false` | `[loss.automask]` present / absent |
//! | `automask_from`, `automask_until`, `automask_release_quantile`, `automask_min_flow`, `automask_margin`, `automask_dsc` | `loss.automask.from`, `.until`, `.release_quantile`, `.min_flow`, `.margin`, `.dsc` |
//! | `relative_dsc_epsilon = true` | `dsc_epsilon = "image-mean"` |
//! | `local_dsc_epsilon = true` | `dsc_epsilon = "local-mean"` |

use toml::{Table, Value};

/// The old flat auto-mask keys and their names inside `[loss.automask]`.
const AUTOMASK_KEYS: [(&str, &str); 6] = [
    ("automask_from", "from"),
    ("automask_until", "until"),
    ("automask_release_quantile", "release_quantile"),
    ("automask_min_flow", "min_flow"),
    ("automask_margin", "margin"),
    ("automask_dsc", "dsc"),
];

/// Whether `root`'s `[loss]` table holds a key of an earlier version.
pub(super) fn has_old_keys(root: &Table) -> bool {
    let Some(Value::Table(loss)) = root.get("loss") else {
        return false;
    };
    matches!(loss.get("automask"), Some(Value::Boolean(_)))
        || AUTOMASK_KEYS.iter().any(|(old, _)| loss.contains_key(*old))
        || loss.contains_key("relative_dsc_epsilon")
        || loss.contains_key("local_dsc_epsilon")
}

/// Whether an old flat auto-mask value is its off value (what every old configuration
/// without the auto-mask holds).
fn is_off(value: &Value) -> bool {
    match value {
        Value::Boolean(b) => !b,
        Value::Integer(i) => *i == 0,
        Value::Float(f) => *f == 0.0,
        _ => false,
    }
}

/// Rewrites the old keys of `root`'s `[loss]` table into today's shape.
///
/// `layer`: `root` is a layer merged on top of a configuration (a recipe, `--config`, one
/// `--set`), not a whole one: there `automask = false` stays, for the merge to turn the
/// auto-mask off, and old keys without `automask` go into a `[loss.automask]` table that merges
/// with the one below. In a whole configuration `automask = false` and old keys at their off
/// values are dropped, and an old key that is not off without the auto-mask is an error, as
/// it was before.
pub(super) fn upgrade(root: &mut Table, layer: bool) -> Result<(), String> {
    let Some(Value::Table(loss)) = root.get_mut("loss") else {
        return Ok(());
    };
    let mut moved = Table::new();
    for (old, new) in AUTOMASK_KEYS {
        if let Some(v) = loss.remove(old) {
            moved.insert(new.to_string(), v);
        }
    }
    match loss.remove("automask") {
        Some(Value::Boolean(true)) => {
            loss.insert("automask".into(), Value::Table(moved));
        }
        Some(Value::Table(mut table)) => {
            for (k, v) in moved {
                if table.contains_key(&k) {
                    return Err(format!(
                        "loss.automask_{k} and loss.automask.{k} are both set: keep \
                         loss.automask.{k}"
                    ));
                }
                table.insert(k, v);
            }
            loss.insert("automask".into(), Value::Table(table));
        }
        Some(Value::Boolean(false)) => {
            if let Some((k, v)) = moved.iter().find(|(_, v)| !is_off(v)) {
                return Err(format!(
                    "loss.automask_{k} = {v} is set with loss.automask = false: it needs the \
                     auto-mask on (today: a [loss.automask] table with {k} = {v})"
                ));
            }
            if layer {
                loss.insert("automask".into(), Value::Boolean(false));
            }
        }
        Some(other) => {
            return Err(format!(
                "loss.automask = {other}: expected a [loss.automask] table (present: on), or \
                 true / false"
            ));
        }
        None if moved.is_empty() => {}
        None if layer => {
            loss.insert("automask".into(), Value::Table(moved));
        }
        None => {
            if let Some((k, v)) = moved.iter().find(|(_, v)| !is_off(v)) {
                return Err(format!(
                    "loss.automask_{k} = {v} is set without the auto-mask: it is \
                     loss.automask.{k} today, inside a [loss.automask] table, whose presence \
                     turns the auto-mask on"
                ));
            }
        }
    }
    let relative = loss.remove("relative_dsc_epsilon");
    let local = loss.remove("local_dsc_epsilon");
    let on = |v: &Option<Value>| matches!(v, Some(Value::Boolean(true)));
    for (key, v) in [
        ("relative_dsc_epsilon", &relative),
        ("local_dsc_epsilon", &local),
    ] {
        if let Some(v) = v {
            if !v.is_bool() {
                return Err(format!("loss.{key} = {v}: expected true or false"));
            }
        }
    }
    let unit = match (on(&relative), on(&local)) {
        (true, true) => {
            return Err(
                "loss.relative_dsc_epsilon and loss.local_dsc_epsilon are both set: \
                        choose one unit for the depth structure difference's ε \
                        (today: loss.dsc_epsilon = \"image-mean\" or \"local-mean\")"
                    .into(),
            )
        }
        (true, false) => Some("image-mean"),
        (false, true) => Some("local-mean"),
        (false, false) => None,
    };
    if let Some(unit) = unit {
        match loss.get("dsc_epsilon") {
            Some(Value::String(s)) if s != unit => {
                return Err(format!(
                    "loss.dsc_epsilon = \"{s}\" and the old key that means \"{unit}\" are both \
                     set: keep loss.dsc_epsilon"
                ));
            }
            _ => {
                loss.insert("dsc_epsilon".into(), Value::String(unit.into()));
            }
        }
    }
    Ok(())
}
