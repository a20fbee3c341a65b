//! Tidy checks over the source tree: every Rust file opens with a `//!` line saying what it is
//! for, and production `unsafe` appears only in the daemon's `sys` module (test code and the
//! test-only counting allocator crate `alloc-count` are exempt; clippy still demands a
//! `// SAFETY:` comment on each block).

use std::path::{Path, PathBuf};

fn rust_files(dir: &Path, found: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let name = entry.file_name();
        if name == "target" || name.to_string_lossy().starts_with('.') {
            continue;
        }
        if path.is_dir() {
            rust_files(&path, found);
        } else if path.extension().is_some_and(|ext| ext == "rs") {
            found.push(path);
        }
    }
}

fn workspace_files() -> Vec<PathBuf> {
    let manifest_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let root = manifest_dir.parent().unwrap_or(manifest_dir).to_path_buf();
    let mut found = Vec::new();
    for crate_dir in [
        "control",
        "plant-sim",
        "shm-types",
        "can",
        "daemon",
        "client",
        "tests",
    ] {
        rust_files(&root.join(crate_dir), &mut found);
    }
    found
}

#[test]
fn every_rust_file_starts_with_a_module_doc_line() {
    let files = workspace_files();
    assert!(files.len() > 10, "found only {} files", files.len());
    let missing: Vec<String> = files
        .iter()
        .filter(|path| {
            let text = std::fs::read_to_string(path).unwrap_or_default();
            !text
                .lines()
                .next()
                .is_some_and(|line| line.starts_with("//!"))
        })
        .map(|path| path.display().to_string())
        .collect();
    assert!(
        missing.is_empty(),
        "files without a leading //! line: {missing:#?}"
    );
}

#[test]
fn unsafe_code_lives_only_in_the_daemon_sys_module_and_test_allocators() {
    let manifest_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let root = manifest_dir.parent().unwrap_or(manifest_dir).to_path_buf();
    let offenders: Vec<String> = workspace_files()
        .iter()
        .filter(|path| {
            let text = std::fs::read_to_string(path).unwrap_or_default();
            let relative = path.strip_prefix(&root).unwrap_or(path);
            let is_allowed = relative.components().any(|part| {
                let part = part.as_os_str();
                part == "sys.rs"
                    || part == "sys"
                    || part == "tests"
                    || part == "benches"
                    || part == "alloc-count"
            });
            !is_allowed
                && text.lines().any(|line| {
                    let code = line.split("//").next().unwrap_or("");
                    code.contains("unsafe {")
                        || code.contains("unsafe fn")
                        || code.contains("unsafe impl")
                })
        })
        .map(|path| path.display().to_string())
        .collect();
    assert!(
        offenders.is_empty(),
        "unsafe outside daemon/src/sys: {offenders:#?}"
    );
}
