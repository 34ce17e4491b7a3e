//! The shape of the source tree: the modules form no import circle, the
//! scene is data that imports no stage, docs/architecture.md's "Layout" names every
//! source file, and the code cites documents that are in the repository.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            sources(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The top-level module a file of `src/` belongs to (`src/light/fast.rs` →
/// `light`); None for the crate root and the executable.
fn module_of(file: &Path) -> Option<String> {
    let rel = file.strip_prefix(Path::new(ROOT).join("src")).unwrap();
    let first = rel.components().next()?.as_os_str().to_string_lossy().into_owned();
    let name = first.trim_end_matches(".rs").to_string();
    (name != "lib" && name != "main").then_some(name)
}

/// The code of a file without comments (a doc link is not an import) and
/// without its unit tests (by convention the last item, `#[cfg(test)] mod
/// tests`), which may reach across modules.
fn code_of(file: &Path) -> String {
    let text = std::fs::read_to_string(file).unwrap();
    let code = match text.find("#[cfg(test)]\nmod tests") {
        Some(n) => &text[..n],
        None => &text,
    };
    code.lines().filter(|l| !l.trim_start().starts_with("//")).collect::<Vec<_>>().join("\n")
}

/// Module → the other top-level modules its code names as `crate::NAME`.
fn import_graph() -> BTreeMap<String, BTreeSet<String>> {
    let mut files = Vec::new();
    sources(&Path::new(ROOT).join("src"), &mut files);
    let modules: BTreeSet<String> = files.iter().filter_map(|f| module_of(f)).collect();
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for file in &files {
        let Some(from) = module_of(file) else { continue };
        let code = code_of(file);
        let deps = graph.entry(from.clone()).or_default();
        for (n, _) in code.match_indices("crate::") {
            let rest = &code[n + "crate::".len()..];
            let name: String = rest.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect();
            if name != from && modules.contains(&name) {
                deps.insert(name);
            }
        }
    }
    graph
}

#[test]
fn modules_form_no_import_circle() {
    let graph = import_graph();
    // Depth-first search; a module met again on the current path closes a circle.
    fn visit(
        m: &str,
        graph: &BTreeMap<String, BTreeSet<String>>,
        path: &mut Vec<String>,
        done: &mut BTreeSet<String>,
    ) {
        if let Some(i) = path.iter().position(|p| p == m) {
            let mut circle = path[i..].to_vec();
            circle.push(m.to_string());
            panic!("import circle: {}", circle.join(" → "));
        }
        if done.contains(m) {
            return;
        }
        path.push(m.to_string());
        for d in graph.get(m).into_iter().flatten() {
            visit(d, graph, path, done);
        }
        path.pop();
        done.insert(m.to_string());
    }
    let mut done = BTreeSet::new();
    for m in graph.keys() {
        visit(m, &graph, &mut Vec::new(), &mut done);
    }
}

#[test]
fn the_scene_is_data_and_imports_no_stage() {
    let graph = import_graph();
    let scene = graph.get("scene").expect("a scene module");
    let stages =
        ["simulate", "detail", "light", "render", "export", "gltf", "glb", "pipeline", "plan", "cli", "vdb"];
    let found: Vec<&String> = scene.iter().filter(|m| stages.contains(&m.as_str())).collect();
    assert!(found.is_empty(), "scene imports {found:?}");
}

#[test]
fn the_architecture_page_names_every_source_file() {
    let readme = std::fs::read_to_string(Path::new(ROOT).join("docs/architecture.md")).unwrap();
    let start = readme.find("## Layout").expect("a Layout section");
    let end = readme[start + 3..].find("\n## ").map_or(readme.len(), |n| start + 3 + n);
    let layout = &readme[start..end];
    let mut files = Vec::new();
    sources(&Path::new(ROOT).join("src"), &mut files);
    let mut missing = Vec::new();
    for file in &files {
        let rel = file.strip_prefix(ROOT).unwrap().to_string_lossy().into_owned();
        let name = file.file_name().unwrap().to_string_lossy().into_owned();
        let dir = file.parent().unwrap().file_name().unwrap().to_string_lossy().into_owned();
        // A file is named by its path, or by its name after its folder's (`light/`… `fast.rs`).
        let named = layout.contains(&rel)
            || layout.contains(rel.trim_start_matches("src/"))
            || (layout.contains(&format!("`{dir}/`")) && layout.contains(&format!("`{name}`")));
        if !named {
            missing.push(rel);
        }
    }
    assert!(missing.is_empty(), "docs/architecture.md's Layout does not name {missing:?}");
    // And every file it names exists.
    for quoted in layout.split('`').skip(1).step_by(2) {
        if quoted.ends_with(".rs") && quoted.contains('/') {
            let path = Path::new(ROOT).join(quoted);
            let in_src = Path::new(ROOT).join("src").join(quoted);
            assert!(
                path.exists() || in_src.exists(),
                "docs/architecture.md's Layout names {quoted}, which does not exist"
            );
        }
    }
}

#[test]
fn the_code_cites_documents_of_the_repository() {
    let mut files = Vec::new();
    sources(&Path::new(ROOT).join("src"), &mut files);
    files.extend(
        ["blender/cumulus_blender.py", "cpp/vdb_bridge.cc", "src/scene/default.toml"]
            .map(|f| Path::new(ROOT).join(f)),
    );
    for file in files.iter().filter(|f| f.exists()) {
        let text = std::fs::read_to_string(file).unwrap();
        assert!(
            !text.contains("DESIGN.md"),
            "{} cites DESIGN.md, which is not in the repository",
            file.display()
        );
        for (n, _) in text.match_indices("docs/") {
            let name: String =
                text[n..].chars().take_while(|c| c.is_alphanumeric() || "/_.-".contains(*c)).collect();
            let name = name.trim_end_matches('.');
            if name.ends_with(".md") {
                assert!(
                    Path::new(ROOT).join(name).exists(),
                    "{} cites {name}, which does not exist",
                    file.display()
                );
            }
        }
    }
}
