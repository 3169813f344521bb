//! The layering of ARCHITECTURE.md, checked over the source: every `crate::<module>` path in a
//! top-level module's code (comments aside) names itself or a module its row allows.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// `(module, allowed modules)` in the order of the table under "## Layers" (bottom up).
fn layers(text: &str) -> Vec<(String, Vec<String>)> {
    let ticked = |cell: &str| -> Vec<String> {
        cell.split('`')
            .skip(1)
            .step_by(2)
            .map(str::to_string)
            .collect()
    };
    text.split("## Layers")
        .nth(1)
        .unwrap_or_default()
        .lines()
        .filter(|l| l.starts_with("| `"))
        .map(|l| {
            let cells: Vec<&str> = l.split('|').collect();
            (ticked(cells[1])[0].clone(), ticked(cells[3]))
        })
        .collect()
}

/// Every `.rs` file under `path` (a file or a folder).
fn sources(path: &Path) -> Vec<PathBuf> {
    if path.is_file() {
        return vec![path.to_path_buf()];
    }
    let mut out = Vec::new();
    for entry in std::fs::read_dir(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())) {
        let p = entry.unwrap_or_else(|e| panic!("{e}")).path();
        if p.is_dir() {
            out.extend(sources(&p));
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
    out
}

/// The top-level modules a source file's code names as `crate::<module>`, with their lines.
fn uses(file: &Path) -> Vec<(String, usize)> {
    let text = std::fs::read_to_string(file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let code = line.split("//").next().unwrap_or_default();
        for part in code.split("crate::").skip(1) {
            let name: String = part
                .chars()
                .take_while(|c| c.is_ascii_lowercase() || *c == '_')
                .collect();
            if !name.is_empty() {
                out.push((name, i + 1));
            }
        }
    }
    out
}

#[test]
fn modules_use_only_the_layers_below_them() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let doc = std::fs::read_to_string(root.join("../../ARCHITECTURE.md"))
        .unwrap_or_else(|e| panic!("ARCHITECTURE.md: {e}"));
    let rows = layers(&doc);
    assert!(rows.len() >= 10, "the layers table was not found: {rows:?}");
    // The table is a layering: a row allows only rows above it (so no cycle can hide in it).
    for (i, (module, allowed)) in rows.iter().enumerate() {
        for used in allowed {
            assert!(
                rows[..i].iter().any(|(m, _)| m == used),
                "ARCHITECTURE.md: `{module}` may use `{used}`, which is not below it"
            );
        }
    }
    let table: BTreeMap<String, Vec<String>> = rows.into_iter().collect();
    let src = root.join("src");
    let mut modules: Vec<String> = std::fs::read_dir(&src)
        .unwrap_or_else(|e| panic!("{e}"))
        .filter_map(|e| {
            let p = e.ok()?.path();
            let name = p.file_stem()?.to_str()?.to_string();
            (p.is_dir() || p.extension().is_some_and(|x| x == "rs")).then_some(name)
        })
        .filter(|n| n != "lib")
        .collect();
    modules.sort();
    modules.dedup();
    let mut wrong = Vec::new();
    for module in &modules {
        let Some(allowed) = table.get(module) else {
            wrong.push(format!("`{module}` has no row in ARCHITECTURE.md's layers"));
            continue;
        };
        let path = if src.join(module).is_dir() {
            src.join(module)
        } else {
            src.join(format!("{module}.rs"))
        };
        for file in sources(&path) {
            for (used, line) in uses(&file) {
                if used != *module && !allowed.contains(&used) {
                    wrong.push(format!(
                        "{}:{line}: `{module}` uses `{used}`",
                        file.strip_prefix(root).unwrap_or(&file).display()
                    ));
                }
            }
        }
    }
    assert!(wrong.is_empty(), "layering broken:\n{}", wrong.join("\n"));
}

/// The check itself sees a use and ignores comments.
#[test]
fn the_check_reads_code_not_comments() {
    let dir = std::env::temp_dir().join(format!("mneme-layering-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    let file = dir.join("x.rs");
    std::fs::write(
        &file,
        "use crate::plan::Mpc;\n// crate::report is mentioned\nlet x = crate::io::f(); // crate::agent\n",
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let found: Vec<String> = uses(&file).into_iter().map(|(m, _)| m).collect();
    assert_eq!(found, ["plan", "io"]);
    let _ = std::fs::remove_dir_all(&dir);
}
