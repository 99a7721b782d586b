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
    // the trajectory log is a leaf: serde only (positions as arrays, no glam)
    (
        "trajectory",
        &[
            "wgpu",
            "candle-core",
            "glam",
            "scene",
            "task",
            "serde_json",
            "clap",
        ],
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
    repository_stands_alone()?;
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
    // the policy's kernel tests (custom ops against candle's own, gradients included) and the
    // AVX-512 agreement test on the AVX2 path as well: without `avx512`, `gemm` runs its AVX2
    // kernels on any CPU (docs/BENCHMARKS.md)
    run(cargo().args(["test", "-p", "policy", "--no-default-features"]))?;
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

/// The repository stands alone (issue 25): every `SPEC §n` / `SPEC §n.m` citation in a `.rs`,
/// `.md`, `.toml` or `.sh` file names a numbered heading of `docs/SPEC.md`, and no file points
/// at the shared folder beside it, except the tests and benches that read the shared test data
/// (`CARGO_MANIFEST_DIR`, three levels up, then `shared/data/…`; absent on a fresh clone).
/// Files are those git tracks or would track (`target/`, `runs/` and the
/// other ignored paths are skipped).
fn repository_stands_alone() -> anyhow::Result<()> {
    let root = workspace_root();
    let spec_path = root.join("docs/SPEC.md");
    let spec = std::fs::read_to_string(&spec_path)
        .with_context(|| format!("cannot read {}", spec_path.display()))?;
    let sections = spec_sections(&spec);
    let out = Command::new("git")
        .args([
            "ls-files",
            "-z",
            "--cached",
            "--others",
            "--exclude-standard",
        ])
        .current_dir(&root)
        .output()
        .context("cannot run git ls-files")?;
    if !out.status.success() {
        bail!(
            "git ls-files failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let mut problems = Vec::new();
    let mut files = 0usize;
    for rel in String::from_utf8_lossy(&out.stdout).split('\0') {
        if rel.is_empty() || rel.starts_with("target/") || rel.starts_with("runs/") {
            continue;
        }
        // a file deleted in the working tree, or not text: nothing to check
        let Ok(text) = std::fs::read_to_string(root.join(rel)) else {
            continue;
        };
        files += 1;
        if [".rs", ".md", ".toml", ".sh"]
            .iter()
            .any(|e| rel.ends_with(e))
        {
            for (line, section) in spec_citations(&text) {
                if !sections.contains(&section) {
                    problems.push(format!(
                        "{rel}:{line}: cites SPEC §{section}, which docs/SPEC.md has no heading for"
                    ));
                }
            }
        }
        for (line, what) in outside_references(rel, &text) {
            problems.push(format!(
                "{rel}:{line}: refers to `{what}`, outside the repository"
            ));
        }
    }
    if !problems.is_empty() {
        bail!(
            "the repository does not stand alone:\n  {}",
            problems.join("\n  ")
        );
    }
    eprintln!(
        "xtask: {files} files: every SPEC citation resolves in docs/SPEC.md ({} headings), no \
         reference outside the repository",
        sections.len()
    );
    Ok(())
}

/// The section numbers of the numbered headings of a markdown text: `## 8. Metrics` gives
/// `8`, `### 8.4 Encounter protocol` gives `8.4`.
fn spec_sections(spec: &str) -> std::collections::BTreeSet<String> {
    spec.lines()
        .filter(|l| l.starts_with('#'))
        .filter_map(|l| l.trim_start_matches('#').split_whitespace().next())
        .map(|tok| tok.strip_suffix('.').unwrap_or(tok))
        .filter(|n| {
            n.split('.')
                .all(|p| !p.is_empty() && p.bytes().all(|b| b.is_ascii_digit()))
        })
        .map(str::to_string)
        .collect()
}

/// The sections cited as `SPEC §n` or `SPEC §n.m` in `text`, with their 1-based line numbers,
/// lists included (`SPEC §1, §3`, `SPEC §5/§6`, `SPEC §2 and §3`). `SPEC` must be a word of its
/// own followed by white space (`SPECIALS`, `SPEC's` are not citations); `SPEC.md §n` counts. A
/// trailing period is punctuation (`SPEC §9.` cites 9).
fn spec_citations(text: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let mut rest = line;
        while let Some(pos) = rest.find("SPEC") {
            let word_start = rest[..pos]
                .chars()
                .next_back()
                .is_none_or(|c| !(c.is_alphanumeric() || c == '_'));
            rest = &rest[pos + "SPEC".len()..];
            if !word_start {
                continue;
            }
            let after = rest.strip_prefix(".md").unwrap_or(rest);
            let mut t = after.trim_start();
            if t.len() == after.len() {
                continue;
            }
            while let Some(num_on) = t.strip_prefix('§') {
                let (num, tail) = section_number(num_on);
                if num.is_empty() {
                    break;
                }
                out.push((i + 1, num.to_string()));
                let sep = tail.trim_start();
                let Some(next) = [",", "/", "and ", "or "]
                    .iter()
                    .find_map(|s| sep.strip_prefix(s))
                else {
                    break;
                };
                t = next.trim_start();
            }
        }
    }
    out
}

/// Splits `s` after its leading section number (`8`, `8.4`; a dot not followed by a digit is
/// left out).
fn section_number(s: &str) -> (&str, &str) {
    let digits = |s: &str| s.bytes().take_while(u8::is_ascii_digit).count();
    let mut end = digits(s);
    if end == 0 {
        return ("", s);
    }
    while s[end..].starts_with('.') && digits(&s[end + 1..]) > 0 {
        end += 1 + digits(&s[end + 1..]);
    }
    s.split_at(end)
}

/// The shared folder beside the repository, relative and absolute (spelt in two pieces so this
/// file does not match itself).
const SHARED_RELATIVE: &str = concat!("..", "/shared/");
const SHARED_ABSOLUTE: &str = concat!("/work", "/shared");

/// Where `text`, the file `rel` (relative to the workspace root), refers to the shared folder
/// outside the repository, with 1-based line numbers. Allowed: the shared *test data* (the
/// folder `data` in it) from a crate's `tests/` or `benches/`.
fn outside_references(rel: &str, text: &str) -> Vec<(usize, &'static str)> {
    let parts: Vec<&str> = rel.split('/').collect();
    let test_code =
        parts.len() > 3 && parts[0] == "crates" && (parts[2] == "tests" || parts[2] == "benches");
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        for (pos, _) in line.match_indices(SHARED_RELATIVE) {
            let tail = &line[pos + SHARED_RELATIVE.len()..];
            let test_data = tail.strip_prefix("data").is_some_and(|t| {
                t.chars()
                    .next()
                    .is_none_or(|c| !(c.is_alphanumeric() || c == '_'))
            });
            if !(test_code && test_data) {
                out.push((i + 1, SHARED_RELATIVE));
            }
        }
        if line.contains(SHARED_ABSOLUTE) {
            out.push((i + 1, SHARED_ABSOLUTE));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The word the citations start with, kept out of this file's own text so the check does
    /// not read these examples as citations.
    const S: &str = "SPEC";

    fn check(text: &str, expected: &[(usize, &str)]) {
        let got = spec_citations(text);
        let got: Vec<(usize, &str)> = got.iter().map(|(l, n)| (*l, n.as_str())).collect();
        assert_eq!(got, expected, "{text:?}");
    }

    #[test]
    fn citations_single_sub_sections_and_punctuation() {
        check(
            &format!("//! Task configuration ({S} §1) with"),
            &[(1, "1")],
        );
        check(&format!("the {S} §9 target"), &[(1, "9")]);
        check(&format!("see {S} §8.4, then"), &[(1, "8.4")]);
        check(&format!("as {S} §9."), &[(1, "9")]);
        check(&format!("{S} §7's PPO"), &[(1, "7")]);
        check(&format!("({S} §3 **+**)"), &[(1, "3")]);
        check(&format!("in {S}.md §10.2 and"), &[(1, "10.2")]);
        check(&format!("{S}\u{a0}§11"), &[(1, "11")]);
    }

    #[test]
    fn citations_lists_and_lines() {
        check(
            &format!("({S} §1, §3, §5, §8)."),
            &[(1, "1"), (1, "3"), (1, "5"), (1, "8")],
        );
        check(&format!("Risk ({S} §5/§6)"), &[(1, "5"), (1, "6")]);
        check(
            &format!("{S} §2 and §3.1 or §4"),
            &[(1, "2"), (1, "3.1"), (1, "4")],
        );
        check(
            &format!("one\n{S} §2\nthree {S} §4 and {S} §5\n"),
            &[(2, "2"), (3, "4"), (3, "5")],
        );
        // a list ends at the first item that is not a section
        check(&format!("({S} §8, `EncounterConfig` §9)"), &[(1, "8")]);
    }

    #[test]
    fn not_citations() {
        check("const SPECIALS: [u8; 4] = [0; 4]; §3", &[]);
        check(&format!("the paper's §5 and {S}'s choice"), &[]);
        check(&format!("{S}: where the paper §5"), &[]);
        check(&format!("X{S} §3, {S}§3, {S} §x, {S} §"), &[]);
        check("paper §4.2", &[]);
    }

    #[test]
    fn headings_give_section_numbers() {
        let spec = "# socnav — title\n\n## 1. Task\n### 1.4 Observations\ntext 2. no\n\
                    ## 10. Command line\n#### 8.4.1 Deep\n## Appendix\n##7. tight\n";
        let got: Vec<String> = spec_sections(spec).into_iter().collect();
        assert_eq!(got, ["1", "1.4", "10", "7", "8.4.1"]);
    }

    #[test]
    fn every_citation_of_the_repository_resolves_in_its_spec() {
        let root = workspace_root();
        let spec = std::fs::read_to_string(root.join("docs/SPEC.md")).unwrap();
        let sections = spec_sections(&spec);
        for n in 1..=11 {
            assert!(sections.contains(&n.to_string()), "docs/SPEC.md lacks §{n}");
        }
        let cited = spec_citations(&format!("{S} §8.4 and §11"));
        assert!(cited.iter().all(|(_, n)| sections.contains(n)), "{cited:?}");
    }

    #[test]
    fn only_test_code_reads_the_shared_test_data() {
        let rel = SHARED_RELATIVE;
        let abs = SHARED_ABSOLUTE;
        let data = format!("        \"/../../{rel}data/scenes/simple_room.glb\"");
        assert_eq!(
            outside_references("crates/scene/tests/it/support.rs", &data),
            []
        );
        assert_eq!(
            outside_references("crates/scene/benches/navmesh.rs", &data),
            []
        );
        let comment = format!("/// The shared folder (`{rel}data` from the root).");
        assert_eq!(
            outside_references("crates/episodes/tests/it/main.rs", &comment),
            []
        );
        // the same line anywhere else, the shared folder's other files, the absolute path
        assert_eq!(
            outside_references("crates/scene/src/lib.rs", &data),
            [(1, SHARED_RELATIVE)]
        );
        assert_eq!(
            outside_references(
                "xtask/src/gen_hm3ds.rs",
                &format!("x\nroot.join(\"{rel}data/a.json\")")
            ),
            [(2, SHARED_RELATIVE)]
        );
        assert_eq!(
            outside_references(
                "crates/scene/tests/it/a.rs",
                &format!("{rel}SPEC.md {rel}database")
            ),
            [(1, SHARED_RELATIVE), (1, SHARED_RELATIVE)]
        );
        assert_eq!(
            outside_references("crates/scene/tests/it/a.rs", &format!("{abs}/data/x.glb")),
            [(1, SHARED_ABSOLUTE)]
        );
        assert_eq!(outside_references("docs/X.md", "the shared 2-core box"), []);
    }
}
