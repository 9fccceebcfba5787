//! The house's structure, read from the source's own paths: no import circle between the files
//! of `sim/`, `learners/` or `server/`, and in `learners/` the layers hold: infrastructure
//! imports no task, a task no method, a method no run (`runs/`, `bench.rs`), and a task
//! reaches another task only through that task's front door, the items its `mod.rs` exports.
//!
//! Every `use` declaration and every `crate::`/`super::`/`self::` path outside comments,
//! strings and `#[cfg(test)]` items is an arrow from its file to the file that defines the
//! item (through `pub use` re-exports). A module's `pub use` of its own children is its front
//! door, not an arrow. The same check runs as `cargo test -p aviary-tests structure`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// A module path inside one crate (`["pvn", "stage1"]`); the crate root is empty.
type ModPath = Vec<String>;

/// One path a file names, with whether it is a `pub use` (a re-export).
#[derive(Debug, Clone)]
struct Named {
    segments: Vec<String>,
    /// The name it is known by here (`as` alias or last segment); `None` for globs.
    alias: Option<String>,
    reexport: bool,
}

/// One crate's source tree: its module files and what each names.
struct SourceTree {
    files: BTreeMap<ModPath, PathBuf>,
    named: BTreeMap<ModPath, Vec<Named>>,
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

/// The module a file is, or `None` for files outside the library's tree (binaries).
fn module_of(src: &Path, file: &Path) -> Option<ModPath> {
    let rel = file.strip_prefix(src).ok()?;
    let mut parts: Vec<String> = rel
        .iter()
        .map(|s| s.to_string_lossy().into_owned())
        .collect();
    let last = parts.pop()?;
    match last.as_str() {
        "lib.rs" if parts.is_empty() => Some(parts),
        "main.rs" if parts.is_empty() => None,
        "mod.rs" => Some(parts),
        name => {
            parts.push(name.trim_end_matches(".rs").to_string());
            Some(parts)
        }
    }
}

/// `text` with comments, string and char literals blanked, and `#[cfg(test)]` items removed.
fn code_only(text: &str) -> String {
    let b: Vec<char> = text.chars().collect();
    let mut out = String::with_capacity(b.len());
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
                    i += 1;
                }
            }
            out.push(' ');
        } else if c == 'r'
            && (next == Some('"') || next == Some('#'))
            && !ident_char(b.get(i.wrapping_sub(1)).copied())
        {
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
            loop {
                if j >= b.len() {
                    break;
                }
                if b[j] == '"' && (0..hashes).all(|h| b.get(j + 1 + h) == Some(&'#')) {
                    j += 1 + hashes;
                    break;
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
                i += 1;
            }
            i += 1;
            out.push_str("\"\"");
        } else if c == '\'' {
            // A char literal ('x', '\n', '\u{..}') or a lifetime ('a).
            if next == Some('\\') {
                i += 2;
                while i < b.len() && b[i] != '\'' {
                    i += 1;
                }
                i += 1;
                out.push_str("' '");
            } else if b.get(i + 2) == Some(&'\'') {
                i += 3;
                out.push_str("' '");
            } else {
                out.push(c);
                i += 1;
            }
        } else {
            out.push(c);
            i += 1;
        }
    }
    remove_test_items(&out)
}

fn ident_char(c: Option<char>) -> bool {
    c.is_some_and(|c| c.is_alphanumeric() || c == '_')
}

/// Drops every item under `#[cfg(test)]`: up to its `;` or its balanced `{ ... }`.
fn remove_test_items(code: &str) -> String {
    let mut out = String::new();
    let mut rest = code;
    while let Some(at) = rest.find("#[cfg(test)]") {
        out.push_str(&rest[..at]);
        let after = &rest[at..];
        let semi = after.find(';').unwrap_or(after.len());
        let brace = after.find('{').unwrap_or(after.len());
        if semi < brace {
            rest = &after[(semi + 1).min(after.len())..];
            continue;
        }
        let mut depth = 0usize;
        let mut end = after.len();
        for (k, ch) in after.char_indices().skip(brace) {
            match ch {
                '{' => depth += 1,
                '}' => {
                    depth -= 1;
                    if depth == 0 {
                        end = k + 1;
                        break;
                    }
                }
                _ => {}
            }
        }
        rest = &after[end..];
    }
    out.push_str(rest);
    out
}

/// Expands a use tree (`a::{b, c::d as e, f::*}`) into paths with their local names.
fn expand_use(tree: &str, prefix: &[String], reexport: bool, out: &mut Vec<Named>) {
    let tree = tree.trim();
    if tree.is_empty() {
        return;
    }
    if let Some(open) = tree.find('{') {
        let head: Vec<String> = split_path(&tree[..open]);
        let mut base = prefix.to_vec();
        base.extend(head);
        let inner = &tree[open + 1..tree.rfind('}').unwrap_or(tree.len())];
        for part in split_top_level(inner) {
            if part.trim() == "self" {
                out.push(Named {
                    alias: base.last().cloned(),
                    segments: base.clone(),
                    reexport,
                });
            } else {
                expand_use(&part, &base, reexport, out);
            }
        }
        return;
    }
    let (path, alias) = match tree.split_once(" as ") {
        Some((p, a)) => (p, Some(a.trim().to_string())),
        None => (tree, None),
    };
    let mut segments = prefix.to_vec();
    segments.extend(split_path(path));
    if segments.last().is_some_and(|s| s == "*") {
        segments.pop();
        out.push(Named {
            segments,
            alias: None,
            reexport,
        });
        return;
    }
    let alias = alias.or_else(|| segments.last().cloned());
    out.push(Named {
        segments,
        alias,
        reexport,
    });
}

fn split_path(p: &str) -> Vec<String> {
    p.split("::")
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .collect()
}

fn split_top_level(s: &str) -> Vec<String> {
    let mut parts = Vec::new();
    let mut depth = 0;
    let mut cur = String::new();
    for c in s.chars() {
        match c {
            '{' => depth += 1,
            '}' => depth -= 1,
            ',' if depth == 0 => {
                parts.push(std::mem::take(&mut cur));
                continue;
            }
            _ => {}
        }
        cur.push(c);
    }
    parts.push(cur);
    parts
}

/// Every path a file's code names: its `use` trees and its inline `crate::`, `super::` and
/// `self::` paths.
fn named_paths(code: &str) -> Vec<Named> {
    let mut out = Vec::new();
    let mut uses = Vec::new();
    for (at, _) in code.match_indices("use") {
        let word_start = !ident_char(code[..at].chars().last());
        let word_end = code[at + 3..].starts_with(char::is_whitespace);
        if !(word_start && word_end) {
            continue;
        }
        // `use` as an item: at the start of a statement, or after `pub`/`pub(...)`.
        let before = code[..at].trim_end();
        let reexport = before.ends_with("pub")
            || before
                .rfind("pub(")
                .is_some_and(|p| before[p..].find(')') == Some(before.len() - p - 1));
        let item_start = reexport
            || before.is_empty()
            || [';', '{', '}', ']'].iter().any(|&c| before.ends_with(c));
        if !item_start {
            continue;
        }
        let end = code[at..].find(';').map_or(code.len(), |e| at + e);
        uses.push((at, end));
        expand_use(&code[at + 3..end], &[], reexport, &mut out);
    }
    // Inline paths outside the use declarations.
    for start_word in ["crate", "super", "self"] {
        for (at, _) in code.match_indices(&format!("{start_word}::")) {
            if ident_char(code[..at].chars().last()) || uses.iter().any(|&(s, e)| at >= s && at < e)
            {
                continue;
            }
            let tail = &code[at..];
            let len = tail
                .find(|c: char| !(c.is_alphanumeric() || c == '_' || c == ':'))
                .unwrap_or(tail.len());
            let segments = split_path(&tail[..len]);
            out.push(Named {
                alias: segments.last().cloned(),
                segments,
                reexport: false,
            });
        }
    }
    out
}

impl SourceTree {
    fn read(src: &Path) -> Self {
        let mut paths = Vec::new();
        rust_files(src, &mut paths);
        let mut files = BTreeMap::new();
        let mut named = BTreeMap::new();
        for p in paths {
            let Some(m) = module_of(src, &p) else {
                continue;
            };
            let code = code_only(&std::fs::read_to_string(&p).unwrap());
            named.insert(m.clone(), named_paths(&code));
            files.insert(m, p);
        }
        Self { files, named }
    }

    /// The absolute form of `segments` as written in module `here`, or `None` for another
    /// crate's path.
    fn absolute(&self, here: &ModPath, segments: &[String]) -> Option<Vec<String>> {
        let mut cur = here.clone();
        let mut rest = segments;
        match rest.first().map(String::as_str) {
            Some("crate") => {
                cur.clear();
                rest = &rest[1..];
            }
            Some("self") => rest = &rest[1..],
            Some("super") => {
                while rest.first().is_some_and(|s| s == "super") {
                    cur.pop();
                    rest = &rest[1..];
                }
            }
            Some(first) => {
                let mut child = cur.clone();
                child.push(first.to_string());
                if !self.files.contains_key(&child) {
                    return None;
                }
            }
            None => return None,
        }
        cur.extend(rest.iter().cloned());
        Some(cur)
    }

    /// How many leading segments of `path` name a module file.
    fn module_prefix_len(&self, path: &[String]) -> usize {
        let mut k = path.len();
        while k > 0 && !self.files.contains_key(&path[..k]) {
            k -= 1;
        }
        k
    }

    /// The module file that defines the item `path` names, following `pub use` re-exports.
    fn defining_module(&self, path: &[String], depth: usize) -> Option<ModPath> {
        let k = self.module_prefix_len(path);
        let module = path[..k].to_vec();
        let Some(item) = path.get(k) else {
            return Some(module);
        };
        if depth < 8 {
            for n in self.named.get(&module).into_iter().flatten() {
                if n.reexport
                    && n.alias.as_deref() == Some(item.as_str())
                    && let Some(abs) = self.absolute(&module, &n.segments)
                {
                    return self.defining_module(&abs, depth + 1).or(Some(module));
                }
            }
        }
        Some(module)
    }

    /// Every path of this crate that a module names: (the module, the path as named, the
    /// path made absolute, the module that defines its item).
    fn resolved(&self) -> Vec<(&ModPath, &Named, Vec<String>, ModPath)> {
        let mut out = Vec::new();
        for (here, named) in &self.named {
            for n in named {
                let Some(abs) = self.absolute(here, &n.segments) else {
                    continue;
                };
                if let Some(target) = self.defining_module(&abs, 0) {
                    out.push((here, n, abs, target));
                }
            }
        }
        out
    }

    /// Arrows between module files, with the absolute paths behind each.
    fn arrows(&self) -> BTreeMap<(ModPath, ModPath), BTreeSet<String>> {
        let mut arrows: BTreeMap<(ModPath, ModPath), BTreeSet<String>> = BTreeMap::new();
        for (here, n, abs, target) in self.resolved() {
            // A module's re-export of its own descendants is its front door.
            let into_own = target.len() > here.len() && target.starts_with(here);
            if target == *here || (n.reexport && into_own) || target.is_empty() {
                continue;
            }
            arrows
                .entry((here.clone(), target))
                .or_default()
                .insert(abs.join("::"));
        }
        arrows
    }
}

/// The strongly connected components with more than one file (Tarjan's algorithm).
fn circles(
    nodes: &[ModPath],
    arrows: &BTreeMap<(ModPath, ModPath), BTreeSet<String>>,
) -> Vec<Vec<ModPath>> {
    let index_of: BTreeMap<&ModPath, usize> =
        nodes.iter().enumerate().map(|(i, n)| (n, i)).collect();
    let mut out_edges = vec![Vec::new(); nodes.len()];
    for (a, b) in arrows.keys() {
        if let (Some(&i), Some(&j)) = (index_of.get(a), index_of.get(b)) {
            out_edges[i].push(j);
        }
    }
    struct Tarjan<'a> {
        edges: &'a [Vec<usize>],
        index: Vec<Option<usize>>,
        low: Vec<usize>,
        on_stack: Vec<bool>,
        stack: Vec<usize>,
        next: usize,
        found: Vec<Vec<usize>>,
    }
    impl Tarjan<'_> {
        fn visit(&mut self, v: usize) {
            self.index[v] = Some(self.next);
            self.low[v] = self.next;
            self.next += 1;
            self.stack.push(v);
            self.on_stack[v] = true;
            for k in 0..self.edges[v].len() {
                let w = self.edges[v][k];
                match self.index[w] {
                    None => {
                        self.visit(w);
                        self.low[v] = self.low[v].min(self.low[w]);
                    }
                    Some(iw) if self.on_stack[w] => self.low[v] = self.low[v].min(iw),
                    Some(_) => {}
                }
            }
            if Some(self.low[v]) == self.index[v] {
                let mut component = Vec::new();
                while let Some(w) = self.stack.pop() {
                    self.on_stack[w] = false;
                    component.push(w);
                    if w == v {
                        break;
                    }
                }
                if component.len() > 1 {
                    self.found.push(component);
                }
            }
        }
    }
    let mut t = Tarjan {
        edges: &out_edges,
        index: vec![None; nodes.len()],
        low: vec![0; nodes.len()],
        on_stack: vec![false; nodes.len()],
        stack: Vec::new(),
        next: 0,
        found: Vec::new(),
    };
    for v in 0..nodes.len() {
        if t.index[v].is_none() {
            t.visit(v);
        }
    }
    t.found
        .into_iter()
        .map(|c| {
            let mut c: Vec<ModPath> = c.into_iter().map(|i| nodes[i].clone()).collect();
            c.sort();
            c
        })
        .collect()
}

fn describe_circles(krate: &str) -> Vec<String> {
    let tree = SourceTree::read(&repo().join(krate).join("src"));
    let nodes: Vec<ModPath> = tree.files.keys().cloned().collect();
    let arrows = tree.arrows();
    circles(&nodes, &arrows)
        .into_iter()
        .map(|c| {
            let members: BTreeSet<&ModPath> = c.iter().collect();
            let ties: Vec<String> = arrows
                .iter()
                .filter(|((a, b), _)| members.contains(a) && members.contains(b))
                .map(|((a, b), names)| {
                    let names: Vec<&str> = names.iter().map(String::as_str).collect();
                    format!("  {} -> {}: {}", a.join("/"), b.join("/"), names.join(", "))
                })
                .collect();
            format!(
                "{krate}: a circle of {} files\n{}",
                c.len(),
                ties.join("\n")
            )
        })
        .collect()
}

#[test]
fn no_import_circle_in_sim_learners_or_server() {
    let found: Vec<String> = ["sim", "learners", "server"]
        .iter()
        .flat_map(|k| describe_circles(k))
        .collect();
    assert!(found.is_empty(), "import circles:\n{}", found.join("\n"));
}

/// learners' layers above the shared infrastructure (every other module): the task families,
/// the methods that stand on them, and the whole runs and benchmarks that combine both.
const TASKS: [&str; 3] = ["orchard", "pvn", "grounding"];
const METHODS: [&str; 1] = ["sureal"];
const RUNS: [&str; 2] = ["runs", "bench"];

#[test]
fn learners_layers_point_down_and_tasks_meet_only_at_front_doors() {
    let tree = SourceTree::read(&repo().join("learners").join("src"));
    let layer = |m: &ModPath| match m.first().map(String::as_str) {
        Some(t) if TASKS.contains(&t) => 1,
        Some(t) if METHODS.contains(&t) => 2,
        Some(t) if RUNS.contains(&t) => 3,
        _ => 0,
    };
    let mut wrong = Vec::new();
    for (here, _, abs, target) in tree.resolved() {
        let (from, to) = (layer(here), layer(&target));
        let from_file = tree.files[here].display().to_string();
        if to > from {
            wrong.push(format!(
                "{from_file}: a lower layer names {}",
                abs.join("::")
            ));
        } else if from == 1
            && to == 1
            && here[0] != target[0]
            // Another task: only what its front door (its mod.rs) names.
            && tree.module_prefix_len(&abs) > 1
        {
            wrong.push(format!(
                "{from_file}: reaches inside another task: {}",
                abs.join("::")
            ));
        }
    }
    wrong.sort();
    wrong.dedup();
    assert!(wrong.is_empty(), "layering broken:\n{}", wrong.join("\n"));
}

#[test]
fn the_check_sees_a_circle_and_a_reexport() {
    // Two files naming each other are one circle; a child re-exported by its parent is not.
    let mut files = BTreeMap::new();
    let mut named = BTreeMap::new();
    let m = |s: &str| -> ModPath {
        s.split('/')
            .filter(|x| !x.is_empty())
            .map(String::from)
            .collect()
    };
    for (path, code) in [
        ("", "pub mod a; pub mod b; pub mod c;"),
        ("a", "use crate::b::Thing; pub fn f() {}"),
        ("b", "pub struct Thing; fn g() { crate::a::f(); }"),
        ("c", "pub mod d; pub use d::Inner; use super::b::Thing;"),
        (
            "c/d",
            "pub struct Inner; fn h() { let _ = crate::c::helper; }",
        ),
    ] {
        files.insert(m(path), PathBuf::from(format!("{path}.rs")));
        named.insert(m(path), named_paths(&code_only(code)));
    }
    let tree = SourceTree { files, named };
    let nodes: Vec<ModPath> = tree.files.keys().cloned().collect();
    let arrows = tree.arrows();
    let found = circles(&nodes, &arrows);
    assert_eq!(found, vec![vec![m("a"), m("b")]], "{arrows:?}");
    assert!(arrows.contains_key(&(m("c/d"), m("c"))));
    assert!(!arrows.contains_key(&(m("c"), m("c/d"))));
    // Strings and comments name nothing.
    assert!(named_paths(&code_only("// crate::x::y\nlet s = \"crate::z\";")).is_empty());
}

/// The longest a function may be, production or test, in lines from `fn` to its closing
/// brace (rustfmt's layout).
const MAX_FUNCTION_LINES: usize = 150;

/// Every function longer than [`MAX_FUNCTION_LINES`] in `text`: (name, first line, lines).
/// A function starts at a line whose first word after its qualifiers is `fn` and ends at the
/// first later line that is a `}` at the same indentation.
fn long_functions(text: &str) -> Vec<(String, usize, usize)> {
    let lines: Vec<&str> = text.lines().collect();
    let mut out = Vec::new();
    for (i, line) in lines.iter().enumerate() {
        let trimmed = line.trim_start();
        let indent = line.len() - trimmed.len();
        let mut words = trimmed.split_whitespace().peekable();
        while words.peek().is_some_and(|w| {
            w.starts_with("pub") || ["async", "const", "unsafe", "extern"].contains(w)
        }) {
            words.next();
        }
        if words.next() != Some("fn") {
            continue;
        }
        let Some(name) = words.next() else {
            continue;
        };
        let name: String = name.chars().take_while(|c| ident_char(Some(*c))).collect();
        // A declaration without a body (in a trait) ends at its `;`.
        let Some(open) = (i..lines.len()).find(|&k| {
            let l = lines[k].trim_end();
            l.ends_with('{') || l.ends_with(';')
        }) else {
            continue;
        };
        if lines[open].trim_end().ends_with(';') {
            continue;
        }
        let close = (open + 1..lines.len()).find(|&k| {
            let l = lines[k];
            l.len() - l.trim_start().len() == indent && l.trim_start().starts_with('}')
        });
        let n = close.map_or(lines.len() - i, |c| c - i + 1);
        if n > MAX_FUNCTION_LINES {
            out.push((name, i + 1, n));
        }
    }
    out
}

#[test]
fn no_function_is_longer_than_150_lines() {
    let mut found = Vec::new();
    for dir in ["proto", "sim", "learners", "server", "tests", "python/src"] {
        let mut files = Vec::new();
        rust_files(&repo().join(dir), &mut files);
        for f in files {
            let text = std::fs::read_to_string(&f).unwrap();
            for (name, line, n) in long_functions(&text) {
                found.push(format!("{}:{line}: fn {name}: {n} lines", f.display()));
            }
        }
    }
    assert!(
        found.is_empty(),
        "functions over {MAX_FUNCTION_LINES} lines (split them):\n{}",
        found.join("\n")
    );
}

#[test]
fn the_length_check_measures_a_function_to_its_closing_brace() {
    let body: String = (0..MAX_FUNCTION_LINES)
        .map(|i| format!("    let x{i} = {i};\n"))
        .collect();
    let long = format!("pub(crate) fn long() {{\n{body}}}\n\nfn short() {{\n}}\n");
    assert_eq!(
        long_functions(&long),
        vec![("long".to_string(), 1, MAX_FUNCTION_LINES + 2)]
    );
    let trait_decl = "trait T {\n    fn f(&self);\n}\n";
    assert!(long_functions(trait_decl).is_empty());
}

/// The `Tensor::random` calls and the seedings of burn's RNG (`.seed(`) in `text` (comments
/// and strings left out), by line.
fn bare_random_draws(text: &str) -> Vec<usize> {
    let code = code_only(text);
    let mut lines: Vec<usize> = code
        .match_indices(".seed(")
        .map(|(i, _)| code[..i].matches('\n').count() + 1)
        .collect();
    for (i, _) in code.match_indices("::random(") {
        let mut start = i.saturating_sub(40);
        while !code.is_char_boundary(start) {
            start -= 1;
        }
        let before = &code[start..i];
        let head = before
            .rsplit(|c: char| c.is_whitespace() || c == '(' || c == '=')
            .next();
        if head.is_some_and(|h| h.starts_with("Tensor")) {
            lines.push(code[..i].matches('\n').count() + 1);
        }
    }
    lines.sort_unstable();
    lines
}

/// burn draws every random tensor from one process-wide RNG, so a draw or a seeding outside
/// `learners::seeded_init` (which seeds and draws under one lock) could land between another
/// thread's seeding and its weights and make a seeded run depend on the test schedule.
#[test]
fn random_tensors_are_drawn_only_under_the_seeded_init_lock() {
    let mut found = Vec::new();
    for dir in ["sim", "learners", "server", "tests", "python/src"] {
        let mut files = Vec::new();
        rust_files(&repo().join(dir), &mut files);
        for f in files.iter().filter(|f| !f.ends_with("seeded_init.rs")) {
            for line in bare_random_draws(&std::fs::read_to_string(f).unwrap()) {
                found.push(format!("{}:{line}", f.display()));
            }
        }
    }
    assert!(
        found.is_empty(),
        "Tensor::random or a seeding of burn's RNG outside seeded_init (use seeded_init::random or seeded):\n{}",
        found.join("\n")
    );
    // The check sees a draw with a turbofish, and not one in a comment.
    let sample = "let a = Tensor::<4>::random(s, d, &dev);\n// Tensor::random(s)\ndev.seed(3);\n";
    assert_eq!(bare_random_draws(sample), [1, 3]);
}
