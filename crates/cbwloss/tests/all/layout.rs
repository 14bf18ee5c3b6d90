//! The source tree reads as the data flow: no two files of the library import each other,
//! directly or around a circle.
//!
//! Each `.rs` file under `src/` is a node. Every path a file names (`use` trees, `crate::...`
//! and `super::...` paths in code; comments and string literals are skipped) is resolved to the
//! file that defines what it names: a module's own file, or, for an item named through a
//! folder module's `mod.rs`, the file of that folder that defines the item (so a re-export does
//! not hide the real dependency). A module root (`lib.rs`, `mod.rs`) naming its own descendants
//! declares or re-exports them and is not an edge. Any strongly connected set of more than one
//! file is a circle, and the test names its files.

use std::{
    collections::{BTreeMap, BTreeSet},
    path::{Path, PathBuf},
};

/// One source file: its module path (`["data", "datasets"]`), whether it is a module root, and
/// its code without comments and string literals.
struct SourceFile {
    module: Vec<String>,
    is_root: bool,
    code: String,
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).expect("src is readable") {
        let path = entry.expect("entry").path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The code of a file without `//` comments and with string and char literals emptied.
fn strip(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for line in text.lines() {
        let mut chars = line.chars().peekable();
        let mut in_str = false;
        while let Some(c) = chars.next() {
            if in_str {
                if c == '\\' {
                    chars.next();
                } else if c == '"' {
                    in_str = false;
                    out.push('"');
                }
                continue;
            }
            if c == '/' && chars.peek() == Some(&'/') {
                break;
            }
            if c == '"' {
                in_str = true;
            }
            out.push(c);
        }
        out.push('\n');
    }
    out
}

fn load(src: &Path) -> Vec<SourceFile> {
    let mut paths = Vec::new();
    rust_files(src, &mut paths);
    paths
        .iter()
        .map(|p| {
            let rel = p.strip_prefix(src).expect("under src");
            let mut module: Vec<String> = rel
                .components()
                .map(|c| c.as_os_str().to_string_lossy().into_owned())
                .collect();
            let file = module.pop().expect("file name");
            let is_root = file == "mod.rs" || file == "lib.rs";
            if !is_root {
                module.push(file.trim_end_matches(".rs").to_string());
            }
            SourceFile {
                module,
                is_root,
                code: strip(&std::fs::read_to_string(p).expect("readable")),
            }
        })
        .collect()
}

/// The identifier-or-`::`-or-brace tokens of a `use` tree.
fn tokens(s: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut chars = s.chars().peekable();
    while let Some(c) = chars.next() {
        if c.is_alphanumeric() || c == '_' {
            cur.push(c);
            continue;
        }
        if !cur.is_empty() {
            out.push(std::mem::take(&mut cur));
        }
        match c {
            ':' if chars.peek() == Some(&':') => {
                chars.next();
                out.push("::".into());
            }
            '{' | '}' | ',' | '*' => out.push(c.to_string()),
            _ => {}
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

/// Expands a `use` tree (`a::{b::C, d}`) into its paths.
fn expand(toks: &[String], i: &mut usize, prefix: Vec<String>, out: &mut Vec<Vec<String>>) {
    let mut path = prefix;
    while *i < toks.len() {
        let t = toks[*i].as_str();
        *i += 1;
        match t {
            "::" => {}
            "{" => {
                loop {
                    expand(toks, i, path.clone(), out);
                    match toks.get(*i).map(String::as_str) {
                        Some(",") => *i += 1,
                        Some("}") => {
                            *i += 1;
                            break;
                        }
                        _ => break,
                    }
                }
                return;
            }
            "," | "}" => {
                *i -= 1;
                break;
            }
            "*" => break,
            "as" => {
                // `a::b as c`: the alias names nothing new.
                *i += 1;
                break;
            }
            name => path.push(name.to_string()),
        }
    }
    out.push(path);
}

/// Every path a file names, as written (`crate`, `super`, `self` or a child module first).
fn named_paths(code: &str) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    // `use` trees.
    let mut rest = code;
    while let Some(pos) = rest.find("use ") {
        let before = rest[..pos].chars().last();
        let after = &rest[pos + 4..];
        rest = after;
        if before.is_some_and(|c| c.is_alphanumeric() || c == '_') {
            continue;
        }
        let Some(end) = after.find(';') else { break };
        let toks = tokens(&after[..end]);
        let mut i = 0;
        expand(&toks, &mut i, Vec::new(), &mut out);
    }
    // Paths in code: `crate::a::b`, `super::a::b`.
    let toks = tokens(code);
    for (i, t) in toks.iter().enumerate() {
        if (t == "crate" || t == "super") && toks.get(i + 1).is_some_and(|n| n == "::") {
            if i > 0 && (toks[i - 1] == "::" || toks[i - 1] == "super") {
                continue;
            }
            let mut path = vec![t.clone()];
            let mut j = i + 1;
            while toks.get(j).is_some_and(|n| n == "::") {
                match toks.get(j + 1) {
                    Some(n) if n.chars().all(|c| c.is_alphanumeric() || c == '_') => {
                        path.push(n.clone());
                        j += 2;
                    }
                    _ => break,
                }
            }
            out.push(path);
        }
    }
    out
}

/// Whether `code` defines an item called `name` (not merely re-exports it).
fn defines(code: &str, name: &str) -> bool {
    let toks = tokens(code);
    toks.windows(2).any(|w| {
        w[1] == name
            && matches!(
                w[0].as_str(),
                "struct" | "enum" | "fn" | "const" | "static" | "type" | "trait" | "union"
            )
    })
}

#[test]
fn no_two_library_files_import_each_other_around_a_circle() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let files = load(&src);
    let index: BTreeMap<Vec<String>, usize> = files
        .iter()
        .enumerate()
        .map(|(i, f)| (f.module.clone(), i))
        .collect();
    let name = |i: usize| -> String {
        let f = &files[i];
        let mut s = f.module.join("/");
        if f.is_root {
            s.push_str(if f.module.is_empty() {
                "lib.rs"
            } else {
                "/mod.rs"
            });
        } else {
            s.push_str(".rs");
        }
        s
    };
    let mut edges: BTreeSet<(usize, usize)> = BTreeSet::new();
    for (from, f) in files.iter().enumerate() {
        // The module `super` and a bare name are relative to.
        let here: Vec<String> = f.module.clone();
        for path in named_paths(&f.code) {
            let Some(first) = path.first() else { continue };
            let mut abs: Vec<String> = match first.as_str() {
                "crate" => Vec::new(),
                "self" => here.clone(),
                "super" => {
                    let mut m = here.clone();
                    m.pop();
                    m
                }
                // A child module of this one (`mod foo;` ... `use foo::X`), else an external
                // crate or a local name.
                other => {
                    let mut m = here.clone();
                    m.push(other.to_string());
                    if !index.contains_key(&m) {
                        continue;
                    }
                    m.pop();
                    m
                }
            };
            let mut segs = match first.as_str() {
                "crate" | "self" | "super" => &path[1..],
                _ => &path[..],
            };
            while segs.first().is_some_and(|s| s == "super") {
                abs.pop();
                segs = &segs[1..];
            }
            // The longest module prefix, then the item after it.
            let mut module = abs.clone();
            let mut item = None;
            for s in segs {
                let mut next = module.clone();
                next.push(s.clone());
                if index.contains_key(&next) {
                    module = next;
                } else {
                    item = Some(s.clone());
                    break;
                }
            }
            let Some(&found) = index.get(&module) else {
                continue;
            };
            let mut target = found;
            if let Some(item) = item {
                if files[target].is_root && !defines(&files[target].code, &item) {
                    // Named through a folder's re-export: the file of the folder defining it.
                    if let Some((_, &i)) = index.iter().find(|(m, &i)| {
                        m.len() > module.len()
                            && m.starts_with(&module)
                            && defines(&files[i].code, &item)
                    }) {
                        target = i;
                    }
                }
            }
            let declares = files[from].is_root && files[target].module.starts_with(&here);
            if target != from && !declares {
                edges.insert((from, target));
            }
        }
    }
    // Tarjan's strongly connected components.
    let n = files.len();
    let mut adj = vec![Vec::new(); n];
    for &(a, b) in &edges {
        adj[a].push(b);
    }
    struct State {
        index: Vec<Option<usize>>,
        low: Vec<usize>,
        on_stack: Vec<bool>,
        stack: Vec<usize>,
        next: usize,
        components: Vec<Vec<usize>>,
    }
    fn connect(v: usize, adj: &[Vec<usize>], s: &mut State) {
        s.index[v] = Some(s.next);
        s.low[v] = s.next;
        s.next += 1;
        s.stack.push(v);
        s.on_stack[v] = true;
        for &w in &adj[v] {
            match s.index[w] {
                None => {
                    connect(w, adj, s);
                    s.low[v] = s.low[v].min(s.low[w]);
                }
                Some(iw) if s.on_stack[w] => s.low[v] = s.low[v].min(iw),
                _ => {}
            }
        }
        if Some(s.low[v]) == s.index[v] {
            let mut component = Vec::new();
            while let Some(w) = s.stack.pop() {
                s.on_stack[w] = false;
                component.push(w);
                if w == v {
                    break;
                }
            }
            s.components.push(component);
        }
    }
    let mut state = State {
        index: vec![None; n],
        low: vec![0; n],
        on_stack: vec![false; n],
        stack: Vec::new(),
        next: 0,
        components: Vec::new(),
    };
    for v in 0..n {
        if state.index[v].is_none() {
            connect(v, &adj, &mut state);
        }
    }
    let circles: Vec<String> = state
        .components
        .iter()
        .filter(|c| c.len() > 1)
        .map(|c| {
            let mut names: Vec<String> = c.iter().map(|&i| name(i)).collect();
            names.sort();
            names.join(" <-> ")
        })
        .collect();
    // The test sees the tree: a few known edges must be there, or the parser is blind.
    let edge = |a: &str, b: &str| edges.iter().any(|&(x, y)| name(x) == a && name(y) == b);
    assert!(
        edge("geometry/project.rs", "kernels/warp.rs"),
        "the parser missed an edge"
    );
    assert!(
        edge("kernels/warp.rs", "geometry/warp.rs"),
        "the parser missed a re-export"
    );
    assert!(
        edge("data/datasets.rs", "data/sequence.rs"),
        "the parser missed a use tree"
    );
    assert!(
        circles.is_empty(),
        "import circles:\n{}",
        circles.join("\n")
    );
}
