//! The preset table equals SPEC §6 (the paper's "Parameter Settings" table) exactly.
//!
//! `tests/data/spec_section6_table.md` is a verbatim copy of the table rows of SPEC §6
//! (made with `awk '/^## 6\. /,/^## 7\. /' shared/SPEC.md | grep '^|'`). When the shared SPEC
//! is present beside the checkout, the copy is also checked against it.

use std::path::Path;

use cbwloss::losses::{LossWeights, Preset};

fn parse_table(text: &str) -> Vec<(String, [f64; 14])> {
    text.lines()
        .filter(|l| l.starts_with('|'))
        .skip(2) // header and separator
        .map(|l| {
            let cells: Vec<&str> = l.trim_matches('|').split('|').map(str::trim).collect();
            assert_eq!(cells.len(), 15, "row `{l}`");
            let nums: Vec<f64> = cells[1..]
                .iter()
                .map(|c| c.parse().expect("number"))
                .collect();
            (cells[0].to_string(), nums.try_into().expect("14 weights"))
        })
        .collect()
}

const COPY: &str = include_str!("../data/spec_section6_table.md");

#[test]
fn presets_equal_the_spec_table_exactly() {
    let rows = parse_table(COPY);
    assert_eq!(rows.len(), 10);
    for ((label, weights), preset) in rows.iter().zip(Preset::ALL) {
        assert_eq!(label, preset.paper_label(), "row order");
        assert_eq!(&preset.weights().to_row(), weights, "weights of `{label}`");
        assert_eq!(Preset::from_name(preset.name()), Some(preset));
    }
    let header: Vec<String> = COPY
        .lines()
        .next()
        .expect("header")
        .trim_matches('|')
        .split('|')
        .map(|c| c.trim().to_string())
        .collect();
    assert_eq!(&header[1..], &LossWeights::COLUMNS.map(String::from)[..]);
}

/// The committed copy of SPEC §6's table (which the test above checks the presets against)
/// is still SPEC §6's. The spec lives outside the repository (`../shared/SPEC.md`), so this
/// runs on request, where it is checked out: `cargo test --release -- --ignored
/// the_copy_matches`. Without the spec it fails: a check that cannot see what it compares is
/// not a pass.
#[test]
#[ignore = "needs ../shared/SPEC.md (outside the repository): run with --ignored where it is"]
fn the_copy_matches_the_shared_spec() {
    let spec = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/SPEC.md");
    let text = std::fs::read_to_string(&spec)
        .unwrap_or_else(|e| panic!("{}: {e} (this check needs the spec)", spec.display()));
    let start = text.find("## 6. ").expect("SPEC has section 6");
    let end = text[start..]
        .find("## 7. ")
        .map(|e| start + e)
        .expect("SPEC has section 7");
    let rows: String = text[start..end]
        .lines()
        .filter(|l| l.starts_with('|'))
        .map(|l| format!("{l}\n"))
        .collect();
    assert_eq!(
        rows, COPY,
        "SPEC §6 changed: update tests/data/spec_section6_table.md and the presets"
    );
}
