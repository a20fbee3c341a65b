//! The shell completions and man pages the Debian package installs (`systemd/shell/`) are what
//! the binaries generate now (`<bin> completions <shell>`, `<bin> man`): a CLI change without
//! regenerating them fails here. Regenerate with `UPDATE_SHELL_FILES=1 cargo test --release -p
//! tdcim-tests --test shell_files`.
#![allow(clippy::unwrap_used)] // Tests may unwrap: a panic is the failure report.

use std::path::PathBuf;

use tdcim_tests::{bin_dir, workspace_root};

const BINARIES: [&str; 3] = ["tdcimd", "tdcim-plant-sim", "tdcim-client"];

/// (arguments, file under `systemd/shell/`) for one binary.
fn shell_files(bin: &str) -> Vec<(Vec<&'static str>, PathBuf)> {
    vec![
        (
            vec!["completions", "bash"],
            PathBuf::from(format!("completions/{bin}.bash")),
        ),
        (
            vec!["completions", "zsh"],
            PathBuf::from(format!("completions/_{bin}")),
        ),
        (
            vec!["completions", "fish"],
            PathBuf::from(format!("completions/{bin}.fish")),
        ),
        (vec!["man"], PathBuf::from(format!("man/{bin}.1"))),
    ]
}

#[test]
fn shipped_completions_and_man_pages_match_the_binaries() {
    let update = std::env::var_os("UPDATE_SHELL_FILES").is_some();
    let dir = workspace_root().join("systemd/shell");
    let mut stale = Vec::new();
    for bin in BINARIES {
        for (args, file) in shell_files(bin) {
            let output = std::process::Command::new(bin_dir().join(bin))
                .args(&args)
                .output()
                .unwrap();
            assert!(
                output.status.success(),
                "{bin} {}: {}",
                args.join(" "),
                String::from_utf8_lossy(&output.stderr)
            );
            assert!(
                !output.stdout.is_empty(),
                "{bin} {} printed nothing",
                args.join(" ")
            );
            let path = dir.join(&file);
            if update {
                std::fs::create_dir_all(path.parent().unwrap()).unwrap();
                std::fs::write(&path, &output.stdout).unwrap();
            } else if std::fs::read(&path).ok().as_deref() != Some(&output.stdout[..]) {
                stale.push(format!(
                    "systemd/shell/{} ({bin} {})",
                    file.display(),
                    args.join(" ")
                ));
            }
        }
    }
    assert!(
        stale.is_empty(),
        "stale, regenerate with UPDATE_SHELL_FILES=1: {}",
        stale.join(", ")
    );
}

#[test]
fn the_bash_completion_offers_the_subcommands() {
    let text = std::fs::read_to_string(
        workspace_root().join("systemd/shell/completions/tdcim-client.bash"),
    )
    .unwrap();
    for subcommand in ["upload", "record", "watch", "plot", "demo", "completions"] {
        assert!(
            text.contains(subcommand),
            "no {subcommand} in the bash completion"
        );
    }
}
