//! The library's module dependency graph has no cycle through two top-level modules.
//!
//! Every source file of `src/` (the library; `main.rs` and `src/cli/` are the binary) is a
//! node; an edge A → B says A names an item of B: a `crate::…`, `super::…` or `self::…` path,
//! or a path through a child module A declares (`mod x;` … `x::…`), resolved to the deepest
//! module that exists. Test modules (`#[cfg(test)]`) and comments are left out. Cycles inside
//! one top-level module (a `mod.rs` re-exporting its children's items, which use the parent's)
//! are that module's own business; a cycle that leaves a top-level module and comes back
//! fails. Run `scripts/module-graph.sh` to print the graph (`MODULE_GRAPH_SRC=DIR` checks
//! another tree, e.g. an older commit's `src/`).

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Module path (`world::sumo::batch`) → source text.
fn modules() -> BTreeMap<String, String> {
    fn walk(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|x| x == "rs") {
                out.push(p);
            }
        }
    }
    // MODULE_GRAPH_SRC: another source tree to check (e.g. an older commit's `src/`).
    let src = std::env::var_os("MODULE_GRAPH_SRC").map_or_else(
        || Path::new(env!("CARGO_MANIFEST_DIR")).join("src"),
        std::path::PathBuf::from,
    );
    let mut files = Vec::new();
    walk(&src, &mut files);
    let mut mods = BTreeMap::new();
    for f in files {
        let rel = f.strip_prefix(&src).unwrap().with_extension("");
        let mut parts: Vec<String> = rel
            .components()
            .map(|c| c.as_os_str().to_string_lossy().into_owned())
            .collect();
        if parts.last().is_some_and(|p| p == "mod") {
            parts.pop();
        }
        if parts == ["main"] || parts == ["lib"] || parts.first().is_some_and(|p| p == "cli") {
            continue;
        }
        mods.insert(parts.join("::"), std::fs::read_to_string(&f).unwrap());
    }
    mods
}

/// The text without comments and without `#[cfg(test)]` items.
fn code(text: &str) -> String {
    let mut out = String::new();
    let mut lines = text.lines();
    while let Some(line) = lines.next() {
        let line = line.split("//").next().unwrap();
        if line.trim() == "#[cfg(test)]" {
            // Skip the item: up to its closing brace (or its `;`).
            let mut depth = 0i32;
            let mut opened = false;
            for l in lines.by_ref() {
                let l = l.split("//").next().unwrap();
                depth += l.matches('{').count() as i32 - l.matches('}').count() as i32;
                opened |= l.contains('{');
                if (opened && depth <= 0) || (!opened && l.trim_end().ends_with(';')) {
                    break;
                }
            }
            continue;
        }
        out.push_str(line);
        out.push('\n');
    }
    out
}

fn ident_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_'
}

/// The paths starting at `rest` (after `prefix::`): `a::b::C`, or each path of a `{…}` group.
fn paths_after(rest: &str) -> Vec<Vec<String>> {
    let mut segs = Vec::new();
    let mut s = rest;
    loop {
        if let Some(group) = s.strip_prefix('{') {
            // One level of grouping: `crate::{a::b, c::{d, e}}` → a::b, c.
            let mut depth = 0;
            let mut end = group.len();
            for (i, c) in group.char_indices() {
                match c {
                    '{' => depth += 1,
                    '}' if depth == 0 => {
                        end = i;
                        break;
                    }
                    '}' => depth -= 1,
                    _ => {}
                }
            }
            let mut out = Vec::new();
            let mut depth = 0;
            let mut start = 0;
            let inner = &group[..end];
            for (i, c) in inner.char_indices().chain([(inner.len(), ',')]) {
                match c {
                    '{' => depth += 1,
                    '}' => depth -= 1,
                    ',' if depth == 0 => {
                        for mut p in paths_after(inner[start..i].trim()) {
                            let mut full = segs.clone();
                            full.append(&mut p);
                            out.push(full);
                        }
                        start = i + 1;
                    }
                    _ => {}
                }
            }
            return out;
        }
        let n = s.find(|c: char| !ident_char(c)).unwrap_or(s.len());
        if n == 0 {
            break;
        }
        segs.push(s[..n].to_string());
        match s[n..].strip_prefix("::") {
            Some(r) => s = r,
            None => break,
        }
    }
    vec![segs]
}

/// The deepest module of `mods` that `path` (absolute segments) names.
fn resolve(mods: &BTreeMap<String, String>, path: &[String]) -> Option<String> {
    (1..=path.len())
        .rev()
        .map(|k| path[..k].join("::"))
        .find(|m| mods.contains_key(m))
}

/// Module → the modules it uses.
fn graph() -> BTreeMap<String, BTreeSet<String>> {
    let mods = modules();
    let mut g = BTreeMap::new();
    for (m, text) in &mods {
        let code = code(text);
        let here: Vec<String> = m.split("::").map(String::from).collect();
        let parent = &here[..here.len() - 1];
        let children: Vec<String> = mods
            .keys()
            .filter_map(|k| k.strip_prefix(&format!("{m}::")))
            .filter(|k| !k.contains("::"))
            .map(String::from)
            .collect();
        let mut deps = BTreeSet::new();
        let mut add = |base: &[String], rest: &str| {
            for p in paths_after(rest) {
                let mut full = base.to_vec();
                full.extend(p);
                if let Some(t) = resolve(&mods, &full)
                    && &t != m
                {
                    deps.insert(t);
                }
            }
        };
        for (i, _) in code.match_indices("::") {
            let before = &code[..i];
            let word_start = before.rfind(|c: char| !ident_char(c)).map_or(0, |k| k + 1);
            let word = &before[word_start..];
            let preceded_by_path = before[..word_start].ends_with("::");
            if preceded_by_path || word.is_empty() {
                continue;
            }
            let rest = &code[i + 2..];
            match word {
                "crate" => add(&[], rest),
                "super" => add(parent, rest),
                "self" => add(&here, rest),
                w if children.iter().any(|c| c == w) => {
                    add(&here, &format!("{w}::{rest}"));
                }
                _ => {}
            }
        }
        g.insert(m.clone(), deps);
    }
    g
}

/// Strongly connected components (Tarjan).
fn sccs(g: &BTreeMap<String, BTreeSet<String>>) -> Vec<Vec<String>> {
    struct T<'a> {
        g: &'a BTreeMap<String, BTreeSet<String>>,
        index: BTreeMap<&'a str, usize>,
        low: BTreeMap<&'a str, usize>,
        stack: Vec<&'a str>,
        on: BTreeSet<&'a str>,
        out: Vec<Vec<String>>,
    }
    fn visit<'a>(t: &mut T<'a>, v: &'a str) {
        let i = t.index.len();
        t.index.insert(v, i);
        t.low.insert(v, i);
        t.stack.push(v);
        t.on.insert(v);
        for w in &t.g[v] {
            let w = w.as_str();
            if !t.index.contains_key(w) {
                visit(t, w);
                let lw = t.low[w];
                let lv = t.low.get_mut(v).unwrap();
                *lv = (*lv).min(lw);
            } else if t.on.contains(w) {
                let iw = t.index[w];
                let lv = t.low.get_mut(v).unwrap();
                *lv = (*lv).min(iw);
            }
        }
        if t.low[v] == t.index[v] {
            let mut comp = Vec::new();
            loop {
                let w = t.stack.pop().unwrap();
                t.on.remove(w);
                comp.push(w.to_string());
                if w == v {
                    break;
                }
            }
            comp.sort();
            t.out.push(comp);
        }
    }
    let mut t = T {
        g,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on: BTreeSet::new(),
        out: Vec::new(),
    };
    for v in g.keys() {
        if !t.index.contains_key(v.as_str()) {
            visit(&mut t, v);
        }
    }
    t.out
}

fn top(m: &str) -> &str {
    m.split("::").next().unwrap()
}

#[test]
fn no_cycle_through_two_top_level_modules() {
    let g = graph();
    println!("module dependency graph of src/ (library; A -> B: A uses B)");
    for (m, deps) in &g {
        let deps: Vec<&str> = deps.iter().map(String::as_str).collect();
        println!("  {m} -> {}", deps.join(", "));
    }
    let comps = sccs(&g);
    let mut bad = Vec::new();
    for c in &comps {
        if c.len() > 1 {
            let tops: BTreeSet<&str> = c.iter().map(|m| top(m)).collect();
            let ok = tops.len() == 1;
            println!(
                "cycle {}: {}",
                if ok {
                    "inside one top-level module (allowed)"
                } else {
                    "THROUGH TOP-LEVEL MODULES"
                },
                c.join(", ")
            );
            if !ok {
                bad.push(c.clone());
            }
        }
    }
    println!(
        "{} modules, {} edges, {} cycles through top-level modules",
        g.len(),
        g.values().map(BTreeSet::len).sum::<usize>(),
        bad.len()
    );
    assert!(bad.is_empty(), "import cycles between modules: {bad:?}");
}

#[test]
fn the_graph_sees_the_edges() {
    // The checker itself: known edges must be found, or the test above proves nothing.
    if std::env::var_os("MODULE_GRAPH_SRC").is_some() {
        return;
    }
    let g = graph();
    for (from, to) in [
        ("eval", "world"),
        ("world::sumo::batch", "eval"),
        ("world", "world::mirror"),
        ("rl::model", "io"),
        ("policy::rl", "rl::model"),
        ("bench", "eval"),
    ] {
        assert!(
            g[from].contains(to),
            "{from} -> {to} not found: {:?}",
            g[from]
        );
    }
    assert!(
        g["io"].iter().all(|d| d == "error"),
        "io uses only error: {:?}",
        g["io"]
    );
}
