//! The README as a script: every ```sh block of `README.md`, in order, run by bash with
//! `set -euo pipefail` in a fresh directory (holding links to the workspace's `target/`,
//! `scenarios/` and `daemon/`), on a private instance (`TDCIM_INSTANCE`), after the README's
//! own two set-up commands (the test binaries are built by the second). A block whose fence is
//! preceded by `<!-- readme-test: skip (reason) -->` is not run; the reason is printed. Whatever
//! the blocks start in the background is killed with their process group when they end.
//! Also: `.ci/run` runs the README's test command, and the README names the Rust version of
//! the workspace's `rust-version`.

#![allow(clippy::unwrap_used)] // Tests may unwrap: a panic is the failure report.

use std::os::unix::process::CommandExt;
use std::process::{Command, Stdio};
use std::time::Duration;

use nix::sys::signal::{Signal, killpg};
use nix::unistd::Pid;
use tdcim_tests::*;

const SKIP_MARKER: &str = "<!-- readme-test: skip (";

/// One ```sh block: its first line number in the README, its text, and the skip reason.
#[derive(Debug)]
struct Block {
    line: usize,
    text: String,
    skip: Option<String>,
}

fn sh_blocks(readme: &str) -> Vec<Block> {
    let mut blocks = Vec::new();
    let mut lines = readme.lines().enumerate();
    let mut last_text_line = "";
    while let Some((index, line)) = lines.next() {
        if line.trim_end() == "```sh" {
            let skip = last_text_line
                .strip_prefix(SKIP_MARKER)
                .and_then(|rest| rest.strip_suffix(") -->"))
                .map(str::to_string);
            let mut text = String::new();
            for (_, line) in lines.by_ref() {
                if line.trim_end() == "```" {
                    break;
                }
                text.push_str(line);
                text.push('\n');
            }
            blocks.push(Block {
                line: index + 1,
                text,
                skip,
            });
        } else if !line.trim().is_empty() {
            last_text_line = line.trim();
        }
    }
    blocks
}

fn readme() -> String {
    std::fs::read_to_string(workspace_root().join("README.md")).unwrap()
}

/// The README's test command: the second command of its first block.
fn test_command(blocks: &[Block]) -> String {
    blocks[0]
        .text
        .lines()
        .filter(|line| !line.starts_with('#') && !line.trim().is_empty())
        .nth(1)
        .unwrap_or_else(|| panic!("the first block has no second command:\n{}", blocks[0].text))
        .to_string()
}

#[test]
fn the_ci_gate_runs_the_readme_s_test_command_and_the_readme_names_the_rust_version() {
    let readme = readme();
    let blocks = sh_blocks(&readme);
    let command = test_command(&blocks);
    assert!(command.contains("cargo test"), "{command}");
    let ci = std::fs::read_to_string(workspace_root().join(".ci/run")).unwrap();
    assert!(
        ci.lines().any(|line| line.trim() == command),
        ".ci/run does not run the README's test command `{command}`"
    );
    let manifest = std::fs::read_to_string(workspace_root().join("Cargo.toml")).unwrap();
    let rust_version = manifest
        .lines()
        .find_map(|line| line.strip_prefix("rust-version = "))
        .unwrap()
        .trim_matches('"');
    assert!(
        readme.contains(&format!("Rust {rust_version} or newer")),
        "the README does not say `Rust {rust_version} or newer` (Cargo.toml's rust-version)"
    );
}

#[test]
fn every_sh_block_of_the_readme_runs_in_order_as_written() {
    let readme = readme();
    let blocks = sh_blocks(&readme);
    assert!(blocks.len() >= 5, "{} sh blocks", blocks.len());
    assert!(
        blocks[0].skip.is_some(),
        "the first block (the two set-up commands) is not run by this test: mark it"
    );
    let mut script = String::from("set -euo pipefail\nset -x\n");
    for block in &blocks {
        match &block.skip {
            Some(reason) => println!("README.md:{}: not run: {reason}", block.line),
            None => {
                script.push_str(&format!("# README.md:{}\n", block.line));
                script.push_str(&block.text);
            }
        }
    }
    let n_run = blocks.iter().filter(|block| block.skip.is_none()).count();
    assert!(n_run >= 4, "only {n_run} blocks run");

    let dir = TempDir::new("readme");
    let target = bin_dir()
        .parent()
        .map(std::path::Path::to_path_buf)
        .unwrap();
    assert_eq!(
        bin_dir().file_name().and_then(|name| name.to_str()),
        Some("release"),
        "the README's commands use target/release: run this test with --release"
    );
    std::os::unix::fs::symlink(&target, dir.path().join("target")).unwrap();
    for name in ["scenarios", "daemon"] {
        std::os::unix::fs::symlink(workspace_root().join(name), dir.path().join(name)).unwrap();
    }
    let script_path = dir.path().join("readme.sh");
    std::fs::write(&script_path, &script).unwrap();
    let log_path = dir.path().join("readme.log");
    let log = std::fs::File::create(&log_path).unwrap();
    let mut child = Command::new("bash")
        .arg(&script_path)
        .current_dir(dir.path())
        .env("TDCIM_INSTANCE", instance("readme"))
        .env_remove("RUST_LOG")
        .stdin(Stdio::null())
        .stdout(log.try_clone().unwrap())
        .stderr(log)
        .process_group(0)
        .spawn()
        .unwrap();
    let group = Pid::from_raw(child.id() as i32);
    // A failure bound, not a timing assertion: the blocks take well under a minute.
    let mut status = None;
    wait_until(Duration::from_secs(600), || {
        status = child.try_wait().unwrap();
        status.is_some()
    });
    // What the blocks left running: nothing when they succeed, for they stop what they start.
    let left_running = killpg(group, None).is_ok();
    let _ = killpg(group, Signal::SIGTERM);
    // A failed block leaves its background pair: SIGTERM (a controlled stop), then SIGKILL
    // for whatever is still there after 10 s, so no test run leaves a plant or daemon behind.
    let emptied = wait_until(Duration::from_secs(10), || killpg(group, None).is_err());
    if !emptied {
        let _ = killpg(group, Signal::SIGKILL);
    }
    if status.is_none() {
        status = Some(child.wait().unwrap());
    }
    let log = std::fs::read_to_string(&log_path).unwrap_or_default();
    let status = status.unwrap();
    assert!(
        status.success(),
        "the README's blocks failed ({status}); the trace (`+` lines are the commands):\n{log}"
    );
    assert!(
        !left_running,
        "the README's blocks left processes running (a block starts what it does not stop):\n{log}"
    );
    println!("{log}");
}
