//! `cargo xtask` commands of this module (owned by the crate they drive).

pub fn scene_info(_args: &[String]) -> anyhow::Result<()> {
    anyhow::bail!("`scene_info` is not built yet")
}

pub fn geodesic(_args: &[String]) -> anyhow::Result<()> {
    anyhow::bail!("`geodesic` is not built yet")
}

pub fn topdown(_args: &[String]) -> anyhow::Result<()> {
    anyhow::bail!("`topdown` is not built yet")
}
