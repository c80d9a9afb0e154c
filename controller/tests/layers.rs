//! The controller's module graph runs one way (DESIGN.md: "Dependencies
//! inside `controller` run one way"):
//!
//! * every top-level module uses only modules of a lower layer ([`LAYERS`]):
//!   no algorithm imports the configuration, the factory or the daemon;
//! * no two sibling modules anywhere in the crate use each other, directly
//!   or around a circle (a parent and its own children may: `mod.rs`
//!   re-exports what its children define and the children use the parent's
//!   shared types).
//!
//! The check reads the sources: every `crate::`, `super::` and `self::`
//! path in code (comments, strings and `#[cfg(test)]` modules left out:
//! tests may reach anywhere), with a parent's `pub use` re-exports resolved
//! to the child that defines the item. Run it alone with
//! `cargo test -p controller --test layers`; a failure prints each edge of
//! the offending circle with the file that makes it.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Top-level modules and their layer: a module may use modules of lower
/// layers only.
const LAYERS: &[(&str, u32)] = &[
    ("alloc_count", 0),
    ("validate", 0),
    ("rt", 0),
    ("qp", 1),
    ("feedback", 1),
    ("path", 1),
    ("estimator", 2),
    ("governor", 3),
    ("mpc", 4),
    ("demo_path", 4),
    ("identify", 4),
    ("reference", 5),
    ("config", 6),
    ("factory", 7),
    ("daemon", 8),
];

/// One module of the crate.
#[derive(Debug, Default)]
struct Module {
    file: PathBuf,
    /// Code with comments, strings and test modules removed.
    code: String,
    children: BTreeSet<String>,
    /// `pub use child::...::Name` re-exports: name -> child.
    reexports: BTreeMap<String, String>,
}

type ModPath = Vec<String>;

/// Blank out comments, string and char literals (keeping line breaks).
fn strip(src: &str) -> String {
    let b: Vec<char> = src.chars().collect();
    let mut out = String::with_capacity(src.len());
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        let next = b.get(i + 1).copied();
        if c == '/' && next == Some('/') {
            while i < b.len() && b[i] != '\n' {
                i += 1;
            }
        } else if c == '/' && next == Some('*') {
            let mut depth = 0;
            while i < b.len() {
                if b[i] == '/' && b.get(i + 1) == Some(&'*') {
                    depth += 1;
                    i += 2;
                } else if b[i] == '*' && b.get(i + 1) == Some(&'/') {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    if b[i] == '\n' {
                        out.push('\n');
                    }
                    i += 1;
                }
            }
        } else if c == 'r' && (next == Some('"') || next == Some('#')) && !ident_char(prev(&b, i)) {
            // Raw string r"..." / r#"..."#.
            let mut j = i + 1;
            let mut hashes = 0;
            while b.get(j) == Some(&'#') {
                hashes += 1;
                j += 1;
            }
            if b.get(j) != Some(&'"') {
                out.push(c);
                i += 1;
                continue;
            }
            j += 1;
            'raw: while j < b.len() {
                if b[j] == '"' && (0..hashes).all(|k| b.get(j + 1 + k) == Some(&'#')) {
                    j += 1 + hashes;
                    break 'raw;
                }
                if b[j] == '\n' {
                    out.push('\n');
                }
                j += 1;
            }
            out.push_str("\"\"");
            i = j;
        } else if c == '"' {
            i += 1;
            while i < b.len() && b[i] != '"' {
                if b[i] == '\\' {
                    i += 1;
                }
                if b.get(i) == Some(&'\n') {
                    out.push('\n');
                }
                i += 1;
            }
            out.push_str("\"\"");
            i += 1;
        } else if c == '\'' {
            // A char literal ('a', '\n', '\u{..}') or a lifetime ('a).
            let close = if next == Some('\\') {
                (i + 2..b.len().min(i + 12)).find(|&j| b[j] == '\'')
            } else if b.get(i + 2) == Some(&'\'') {
                Some(i + 2)
            } else {
                None
            };
            match close {
                Some(j) => {
                    out.push_str("' '");
                    i = j + 1;
                }
                None => {
                    out.push(c);
                    i += 1;
                }
            }
        } else {
            out.push(c);
            i += 1;
        }
    }
    out
}

fn prev(b: &[char], i: usize) -> char {
    if i == 0 { ' ' } else { b[i - 1] }
}

fn ident_char(c: char) -> bool {
    c.is_alphanumeric() || c == '_'
}

/// End (exclusive) of the brace block whose `{` is at `open`.
fn block_end(code: &[char], open: usize) -> usize {
    let mut depth = 0;
    for (j, &c) in code.iter().enumerate().skip(open) {
        match c {
            '{' => depth += 1,
            '}' => {
                depth -= 1;
                if depth == 0 {
                    return j + 1;
                }
            }
            _ => {}
        }
    }
    code.len()
}

/// Remove `#[cfg(test)]` items (inline test modules and `mod tests;`);
/// returns the code and the names of the removed out-of-line modules.
fn drop_test_items(code: &str) -> (String, BTreeSet<String>) {
    let c: Vec<char> = code.chars().collect();
    let s: String = c.iter().collect();
    let mut out = String::new();
    let mut skipped = BTreeSet::new();
    let mut i = 0;
    while let Some(off) = s[byte(&c, i)..].find("#[cfg(test)]") {
        let at = char_index(&c, byte(&c, i) + off);
        out.extend(&c[i..at]);
        // The item after the attribute: up to `;` or a whole `{}` block.
        let mut j = at + "#[cfg(test)]".len();
        while j < c.len() && c[j] != ';' && c[j] != '{' {
            j += 1;
        }
        let head: String = c[at..j].iter().collect();
        if j < c.len() && c[j] == ';' {
            if let Some(name) = head.split_whitespace().skip_while(|w| *w != "mod").nth(1) {
                skipped.insert(name.to_string());
            }
            i = j + 1;
        } else {
            i = block_end(&c, j);
        }
    }
    out.extend(&c[i.min(c.len())..]);
    (out, skipped)
}

fn byte(c: &[char], i: usize) -> usize {
    c[..i].iter().map(|ch| ch.len_utf8()).sum()
}

fn char_index(c: &[char], byte_pos: usize) -> usize {
    let mut b = 0;
    for (i, ch) in c.iter().enumerate() {
        if b >= byte_pos {
            return i;
        }
        b += ch.len_utf8();
    }
    c.len()
}

/// `mod name;` declarations (with or without `pub`, `pub(crate)`).
fn declared_modules(code: &str) -> Vec<String> {
    let mut v = Vec::new();
    for stmt in code.split(';') {
        let words: Vec<&str> = stmt.split_whitespace().collect();
        if let Some(k) = words.iter().position(|w| *w == "mod")
            && k + 2 == words.len()
        {
            v.push(words[k + 1].to_string());
        }
    }
    v
}

/// Every path tree starting at `crate::`, `super::` or `self::`, expanded
/// (groups `{a, b::c}` flattened), as segment lists with the root keyword
/// first.
fn paths(code: &str) -> Vec<Vec<String>> {
    let c: Vec<char> = code.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < c.len() {
        if ident_char(c[i]) && (i == 0 || !ident_char(c[i - 1]) && c[i - 1] != ':') {
            let start = i;
            while i < c.len() && ident_char(c[i]) {
                i += 1;
            }
            let word: String = c[start..i].iter().collect();
            if matches!(word.as_str(), "crate" | "super" | "self")
                && c[i..].starts_with(&[':', ':'])
            {
                let mut prefix = vec![word];
                parse_tree(&c, &mut i, &mut prefix, &mut out);
            }
        } else {
            i += 1;
        }
    }
    out
}

/// At `*i` just after a segment: read `::seg::seg...` or `::{...}`.
fn parse_tree(c: &[char], i: &mut usize, prefix: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
    loop {
        skip_ws(c, i);
        if !c[*i..].starts_with(&[':', ':']) {
            out.push(prefix.clone());
            return;
        }
        *i += 2;
        skip_ws(c, i);
        if c.get(*i) == Some(&'{') {
            *i += 1;
            loop {
                skip_ws(c, i);
                if c.get(*i) == Some(&'}') || *i >= c.len() {
                    *i += 1;
                    return;
                }
                let mut sub = prefix.clone();
                read_segment(c, i, &mut sub);
                parse_tree(c, i, &mut sub, out);
                skip_ws(c, i);
                // `as name`, then `,` or `}`.
                while *i < c.len() && c[*i] != ',' && c[*i] != '}' {
                    *i += 1;
                }
                if c.get(*i) == Some(&',') {
                    *i += 1;
                }
            }
        }
        if !read_segment(c, i, prefix) {
            out.push(prefix.clone());
            return;
        }
    }
}

fn read_segment(c: &[char], i: &mut usize, into: &mut Vec<String>) -> bool {
    skip_ws(c, i);
    let start = *i;
    while *i < c.len() && (ident_char(c[*i]) || c[*i] == '*') {
        *i += 1;
    }
    if *i == start {
        return false;
    }
    into.push(c[start..*i].iter().collect());
    true
}

fn skip_ws(c: &[char], i: &mut usize) {
    while *i < c.len() && c[*i].is_whitespace() {
        *i += 1;
    }
}

struct Crate {
    modules: BTreeMap<ModPath, Module>,
}

impl Crate {
    fn load(src: &Path) -> Self {
        let mut c = Crate {
            modules: BTreeMap::new(),
        };
        c.load_module(vec![], src.join("lib.rs"), src.to_path_buf());
        c
    }

    fn load_module(&mut self, path: ModPath, file: PathBuf, dir: PathBuf) {
        let text = std::fs::read_to_string(&file)
            .unwrap_or_else(|e| panic!("cannot read {}: {e}", file.display()));
        let (code, test_mods) = drop_test_items(&strip(&text));
        let children: Vec<String> = declared_modules(&code)
            .into_iter()
            .filter(|m| !test_mods.contains(m))
            .collect();
        let mut reexports = BTreeMap::new();
        for stmt in code.split(';') {
            let t = stmt.trim();
            if let Some(rest) = t.strip_prefix("pub use ") {
                let rest = rest.trim_start_matches("self::");
                for p in paths(&format!("self::{rest}")) {
                    if p.len() >= 3 && children.contains(&p[1]) {
                        reexports.insert(p.last().unwrap().clone(), p[1].clone());
                    }
                }
            }
        }
        for ch in &children {
            let flat = dir.join(format!("{ch}.rs"));
            let (f, d) = if flat.exists() {
                (flat, dir.join(ch))
            } else {
                (dir.join(ch).join("mod.rs"), dir.join(ch))
            };
            let mut p = path.clone();
            p.push(ch.clone());
            self.load_module(p, f, d);
        }
        self.modules.insert(
            path,
            Module {
                file,
                code,
                children: children.into_iter().collect(),
                reexports,
            },
        );
    }

    /// The module a path from module `from` lands in.
    fn resolve(&self, from: &ModPath, p: &[String]) -> Option<ModPath> {
        let mut at: ModPath = match p[0].as_str() {
            "crate" => vec![],
            "self" => from.clone(),
            "super" => from[..from.len().checked_sub(1)?].to_vec(),
            _ => return None,
        };
        let mut k = 1;
        while k < p.len() && p[k] == "super" {
            at.pop();
            k += 1;
        }
        for seg in &p[k..] {
            let m = self.modules.get(&at)?;
            if m.children.contains(seg) {
                at.push(seg.clone());
            } else if let Some(child) = m.reexports.get(seg) {
                at.push(child.clone());
                break;
            } else {
                break;
            }
        }
        Some(at)
    }

    /// Edges between siblings: parent -> (child, child) -> file making it.
    fn sibling_edges(&self) -> BTreeMap<ModPath, BTreeMap<(String, String), String>> {
        let mut edges: BTreeMap<ModPath, BTreeMap<(String, String), String>> = BTreeMap::new();
        for (from, m) in &self.modules {
            for p in paths(&m.code) {
                let Some(to) = self.resolve(from, &p) else {
                    continue;
                };
                let common = from.iter().zip(&to).take_while(|(a, b)| a == b).count();
                if common == from.len() || common == to.len() {
                    continue; // the module itself, an ancestor or a descendant
                }
                edges
                    .entry(from[..common].to_vec())
                    .or_default()
                    .entry((from[common].clone(), to[common].clone()))
                    .or_insert_with(|| format!("{} ({})", m.file.display(), p.join("::")));
            }
        }
        edges
    }
}

/// The edges that lie on a circle: `a -> b` where `b` reaches `a`.
fn cyclic_edges(edges: &BTreeMap<(String, String), String>) -> Vec<(String, String)> {
    let mut adj: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
    for (a, b) in edges.keys() {
        adj.entry(a).or_default().push(b);
    }
    let reaches = |from: &str, to: &str| {
        let mut seen = BTreeSet::new();
        let mut todo = vec![from];
        while let Some(n) = todo.pop() {
            if n == to {
                return true;
            }
            if seen.insert(n) {
                todo.extend(adj.get(n).into_iter().flatten().copied());
            }
        }
        false
    };
    edges
        .keys()
        .filter(|(a, b)| reaches(b, a))
        .cloned()
        .collect()
}

fn controller() -> Crate {
    Crate::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"))
}

#[test]
fn top_level_modules_use_only_lower_layers() {
    let krate = controller();
    let layer: BTreeMap<&str, u32> = LAYERS.iter().copied().collect();
    let root = &krate.modules[&vec![]];
    for child in &root.children {
        assert!(
            layer.contains_key(child.as_str()) || child == "main",
            "top-level module `{child}` has no layer in LAYERS: add it where it belongs"
        );
    }
    let edges = krate.sibling_edges();
    let mut wrong = Vec::new();
    for ((a, b), site) in edges.get(&vec![]).into_iter().flatten() {
        if layer[a.as_str()] <= layer[b.as_str()] {
            wrong.push(format!(
                "{a} (layer {}) uses {b} (layer {}): {site}",
                layer[a.as_str()],
                layer[b.as_str()]
            ));
        }
    }
    assert!(
        wrong.is_empty(),
        "upward or sideways uses:\n{}",
        wrong.join("\n")
    );
}

#[test]
fn no_import_circle_among_siblings() {
    let krate = controller();
    let mut circles = Vec::new();
    for (parent, e) in krate.sibling_edges() {
        let at = if parent.is_empty() {
            "crate".to_string()
        } else {
            parent.join("::")
        };
        for (a, b) in cyclic_edges(&e) {
            circles.push(format!(
                "in {at}: {a} -> {b}: {}",
                e[&(a.clone(), b.clone())]
            ));
        }
    }
    assert!(
        circles.is_empty(),
        "edges on import circles:\n{}",
        circles.join("\n")
    );
}

#[test]
fn the_checker_sees_circles_and_groups() {
    // The parser itself, on a snippet: groups, renames, nested groups,
    // comments and strings ignored.
    let code = strip(
        "use crate::{a::X, b::{c::Y, Z as W}};\n\
         // crate::commented::Out\n\
         let s = \"crate::in_string\";\n\
         fn f() { super::d::e(); }",
    );
    let p: BTreeSet<String> = paths(&code).into_iter().map(|v| v.join("::")).collect();
    let want: BTreeSet<String> = [
        "crate::a::X",
        "crate::b::c::Y",
        "crate::b::Z",
        "super::d::e",
    ]
    .into_iter()
    .map(String::from)
    .collect();
    assert_eq!(p, want);
    let mut e = BTreeMap::new();
    e.insert(("a".to_string(), "b".to_string()), String::new());
    e.insert(("b".to_string(), "c".to_string()), String::new());
    e.insert(("a".to_string(), "d".to_string()), String::new());
    assert!(cyclic_edges(&e).is_empty());
    e.insert(("c".to_string(), "a".to_string()), String::new());
    let on_circle: Vec<String> = cyclic_edges(&e)
        .into_iter()
        .map(|(a, b)| format!("{a}{b}"))
        .collect();
    assert_eq!(on_circle, ["ab", "bc", "ca"]);
    let (kept, skipped) = drop_test_items(
        "fn a() {}\n#[cfg(test)]\nmod tests { use crate::x::Y; }\n#[cfg(test)]\nmod more;\nfn b() {}",
    );
    assert!(
        !kept.contains("crate::x") && kept.contains("fn b"),
        "{kept}"
    );
    assert!(skipped.contains("more"));
}
