//! Finds the git commit the server is built from, for reproducibility receipts: `git
//! rev-parse HEAD` in the checkout, else the `CSDLAB_COMMIT` variable (the Dockerfile
//! passes it, having no `.git`), else "unknown". Reads nothing from the network.

use std::path::Path;
use std::process::Command;

fn main() {
    println!("cargo:rerun-if-env-changed=CSDLAB_COMMIT");
    let commit = git_head().or_else(|| {
        std::env::var("CSDLAB_COMMIT")
            .ok()
            .filter(|c| !c.trim().is_empty())
    });
    println!(
        "cargo:rustc-env=CSDLAB_BUILD_COMMIT={}",
        commit.as_deref().map_or("unknown", str::trim)
    );
}

fn git_head() -> Option<String> {
    let output = Command::new("git")
        .args(["rev-parse", "HEAD"])
        .output()
        .ok()?;
    if !output.status.success() {
        return None;
    }
    // Rebuild when HEAD moves: HEAD itself, the branch it names, and packed refs.
    if let Some(dir) = git_path("HEAD") {
        println!("cargo:rerun-if-changed={dir}");
    }
    if let Ok(symbolic) = Command::new("git")
        .args(["symbolic-ref", "-q", "HEAD"])
        .output()
        && symbolic.status.success()
        && let Some(reference) = git_path(String::from_utf8_lossy(&symbolic.stdout).trim())
    {
        println!("cargo:rerun-if-changed={reference}");
    }
    if let Some(packed) = git_path("packed-refs") {
        println!("cargo:rerun-if-changed={packed}");
    }
    let commit = String::from_utf8(output.stdout).ok()?;
    Some(commit.trim().to_string())
}

/// A path inside the git directory (a worktree's HEAD is in its own, its refs common).
fn git_path(name: &str) -> Option<String> {
    let output = Command::new("git")
        .args(["rev-parse", "--git-path", name])
        .output()
        .ok()?;
    let path = String::from_utf8(output.stdout).ok()?.trim().to_string();
    let path = std::fs::canonicalize(Path::new(&path)).ok()?;
    Some(path.to_string_lossy().into_owned())
}
