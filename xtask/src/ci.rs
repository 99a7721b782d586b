//! `cargo xtask test` and `cargo xtask ci`: the README's test command and everything CI checks.
//!
//! `test` installs the system packages the tests need when it runs as root and they are
//! missing (Mesa's Vulkan driver for the renderer, Open MPI for DD-PPO, Chromium for the
//! report check), then runs the whole suite. `ci` adds formatting, lints, docs and the layering
//! checks. `.ci/run` calls `cargo xtask ci`.

use anyhow::{Context, bail};
use std::path::{Path, PathBuf};
use std::process::Command;

/// Debian packages the test suite needs, with a file that shows each is installed: the lines of
/// `.ci/apt-packages` (`package probe-file`), which `.ci/run` reads too, before its first build.
fn apt_packages() -> Vec<(&'static str, &'static str)> {
    include_str!("../../.ci/apt-packages")
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .filter_map(|l| l.split_once(' '))
        .map(|(pkg, probe)| (pkg, probe.trim()))
        .collect()
}

/// The probe file of `package` in `.ci/apt-packages`.
fn probe(package: &str) -> Option<&'static str> {
    apt_packages()
        .into_iter()
        .find(|(p, _)| *p == package)
        .map(|(_, probe)| probe)
}

fn installed(package: &str) -> bool {
    probe(package).is_some_and(|p| Path::new(p).exists())
}

/// DD-PPO (`trainer/distributed`) is built and tested when MPI and libclang (for its bindings)
/// are installed; `.ci/run` makes the same choice for its one build.
fn mpi_available() -> bool {
    ["libopenmpi-dev", "openmpi-bin", "libclang-dev"]
        .iter()
        .all(|p| installed(p))
}

/// The feature arguments of every build and test command (one feature set: nothing is
/// compiled twice).
fn feature_args() -> Vec<&'static str> {
    if mpi_available() {
        vec!["--features", "trainer/distributed"]
    } else {
        Vec::new()
    }
}

/// Crates that must not depend on the named packages (the layering invariants of
/// docs/ARCHITECTURE.md), one row per workspace crate. Libraries know no `clap` (only
/// binaries parse the command line), and no crate depends on a binary crate (`trainer`,
/// `evaluator`, `xtask`): what both binaries need lives in `runtime`.
const LAYERING: &[(&str, &[&str])] = &[
    ("scene", &["wgpu", "candle-core", "pedsim", "task", "clap"]),
    ("proximity", &["wgpu", "candle-core", "scene", "clap"]),
    ("pedsim", &["wgpu", "candle-core", "task", "clap"]),
    (
        "task",
        &["wgpu", "candle-core", "render", "encounters", "clap"],
    ),
    ("episodes", &["wgpu", "candle-core", "task", "clap"]),
    (
        "encounters",
        &["wgpu", "candle-core", "scene", "task", "pedsim", "clap"],
    ),
    ("render", &["candle-core", "clap"]),
    ("policy", &["wgpu", "scene", "task", "clap"]),
    ("ppo", &["wgpu", "scene", "task", "policy", "clap"]),
    (
        "runtime",
        &["clap", "encounters", "trainer", "evaluator", "xtask"],
    ),
    ("trainer", &["evaluator", "xtask", "encounters"]),
    ("evaluator", &["trainer", "xtask"]),
    ("xtask", &["trainer", "evaluator", "candle-core"]),
    ("socnav-tests", &["trainer", "evaluator", "xtask"]),
    // the one plotting stack is a leaf: plotters, image and its embedded font only
    (
        "plotting",
        &["wgpu", "candle-core", "scene", "task", "encounters", "clap"],
    ),
    // the TensorBoard event writer is a leaf: std and thiserror only
    (
        "tblog",
        &["wgpu", "candle-core", "scene", "task", "plotters", "clap"],
    ),
];

pub(crate) fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("xtask sits in the workspace")
        .to_path_buf()
}

/// Runs `cmd` from the workspace root, printing it first; a non-zero exit is an error.
pub(crate) fn run(cmd: &mut Command) -> anyhow::Result<()> {
    eprintln!("xtask: running {cmd:?}");
    let started = std::time::Instant::now();
    let status = cmd
        .current_dir(workspace_root())
        .status()
        .with_context(|| format!("cannot start {cmd:?}"))?;
    if !status.success() {
        bail!("{cmd:?} failed with {status}");
    }
    eprintln!(
        "xtask: {:?} took {:.0} s",
        cmd.get_program(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .map(|o| o.stdout.starts_with(b"0"))
        .unwrap_or(false)
}

/// Installs the missing apt packages when root; otherwise says what is missing.
fn install_system_packages() -> anyhow::Result<()> {
    let missing: Vec<&str> = apt_packages()
        .into_iter()
        .filter(|(_, probe)| !Path::new(probe).exists())
        .map(|(pkg, _)| pkg)
        .collect();
    if missing.is_empty() {
        return Ok(());
    }
    if !is_root() {
        eprintln!(
            "xtask: not root, so not installing {}; tests that need them will skip or fail \
             (install them with: sudo apt-get install -y {})",
            missing.join(" "),
            missing.join(" ")
        );
        return Ok(());
    }
    eprintln!("xtask: installing {}", missing.join(" "));
    run(Command::new("apt-get").arg("update").arg("-qq"))?;
    run(Command::new("apt-get")
        .args(["install", "-y", "-qq", "--no-install-recommends"])
        .args(&missing)
        .env("DEBIAN_FRONTEND", "noninteractive"))
}

fn cargo() -> Command {
    Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
}

/// `cargo xtask test [cargo test args]`: install what the tests need, then run them all.
pub fn test(args: &[String]) -> anyhow::Result<()> {
    install_system_packages()?;
    let mut cmd = cargo();
    cmd.args(["test", "--workspace"])
        .args(feature_args())
        .args(&args[1..]);
    if installed("mesa-vulkan-drivers") {
        // lavapipe is installed: the renderer's tests must really render, never skip
        cmd.env("SOCNAV_REQUIRE_GPU_ADAPTER", "1");
    }
    if installed("chromium") {
        // the evaluator's report is loaded in headless Chromium and must show no console errors
        cmd.env("SOCNAV_CHROMIUM_TESTS", "1");
    }
    if let Some(dir) = private_runtime_dir()? {
        cmd.env("XDG_RUNTIME_DIR", dir);
    }
    run(&mut cmd)
}

/// On a headless machine without `XDG_RUNTIME_DIR`, Mesa's window-system probe prints
/// "error: XDG_RUNTIME_DIR is invalid or not set" once per wgpu instance: hundreds of lines in
/// a test run. The tests get a private one under `target/` instead (mode 0700, as Mesa wants).
fn private_runtime_dir() -> anyhow::Result<Option<PathBuf>> {
    use std::os::unix::fs::PermissionsExt;
    if std::env::var_os("XDG_RUNTIME_DIR").is_some_and(|d| Path::new(&d).is_dir()) {
        return Ok(None);
    }
    let dir = workspace_root().join("target").join("xdg-runtime");
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700))
        .with_context(|| format!("cannot make {} private", dir.display()))?;
    Ok(Some(dir))
}

/// `cargo xtask ci`: everything `.ci/run` checks.
pub fn ci(_args: &[String]) -> anyhow::Result<()> {
    run(cargo().args(["fmt", "--all", "--check"]))?;
    if linted_build() {
        // `.ci/run` built every target with clippy as the rustc wrapper (`-D warnings`)
        eprintln!("xtask: clippy ran as the rustc wrapper of the build (-D warnings)");
    } else {
        run(cargo()
            .args(["clippy", "--workspace", "--all-targets"])
            .args(feature_args())
            .args(["--", "-D", "warnings"]))?;
    }
    layering()?;
    test(&["test".to_string()])?;
    // the evaluator end to end, then its index.html in headless Chromium without console errors
    // (`--workspace` keeps the test build's feature set, so nothing is recompiled)
    run(cargo()
        .args(["build", "--workspace", "--bins", "--tests", "--examples"])
        .args(feature_args()))?;
    run(
        Command::new(workspace_root().join("target/debug/evaluator"))
            .args(["--agent", "oracle", "--episodes", "6", "--seeds", "1"])
            .args(["--out", "target/ci-report", "--quiet"]),
    )?;
    run(
        Command::new(workspace_root().join("target/debug/check-report"))
            .arg("target/ci-report/index.html"),
    )?;
    // DD-PPO: 2 MPI ranks hold bit-identical parameters after 3 updates
    if mpi_available() {
        run(Command::new("bash").arg("crates/trainer/scripts/ddppo-sync-check.sh"))?;
    } else {
        bail!(
            "the DD-PPO sync check needs MPI: apt-get install -y libopenmpi-dev openmpi-bin clang libclang-dev"
        );
    }
    if std::env::var_os("SOCNAV_CI_DOCS").is_some() {
        // off by default: rustdoc needs its own check build of every dependency (minutes)
        run(cargo()
            .args(["doc", "--workspace", "--no-deps"])
            .env("RUSTDOCFLAGS", "-D warnings"))?;
    }
    eprintln!("xtask: ci passed");
    Ok(())
}

/// Whether this process runs under `.ci/run`'s build, which ran clippy as the workspace's rustc
/// wrapper: then the checks reuse its artifacts (same environment, same fingerprints) and a
/// separate `cargo clippy` (a second check build of every dependency) is not needed.
fn linted_build() -> bool {
    std::env::var_os("SOCNAV_CI_LINTED_BUILD").is_some()
        && std::env::var("RUSTC_WORKSPACE_WRAPPER").is_ok_and(|w| w.contains("clippy-driver"))
        && std::env::var("CLIPPY_ARGS").is_ok_and(|a| a.contains("warnings"))
}

/// Checks the layering invariants mechanically with `cargo tree -i`.
fn layering() -> anyhow::Result<()> {
    for (krate, forbidden) in LAYERING {
        for dep in *forbidden {
            let out = cargo()
                .args(["tree", "-p", krate, "-e", "normal", "-i", dep])
                .current_dir(workspace_root())
                .output()
                .context("cannot run cargo tree")?;
            let text = String::from_utf8_lossy(&out.stdout);
            if out.status.success() && text.lines().any(|l| l.starts_with(dep)) {
                bail!(
                    "layering: `{krate}` must not depend on `{dep}`, but cargo tree finds:\n{text}"
                );
            }
        }
    }
    eprintln!("xtask: layering invariants hold");
    Ok(())
}
