//! `cargo xtask` commands of this module (owned by the crate they drive).

pub fn run(_args: &[String]) -> anyhow::Result<()> {
    anyhow::bail!("`run` is not built yet")
}
