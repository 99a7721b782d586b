//! `cargo xtask <command>`: developer and dataset commands.
//!
//! Each command lives in its own module with a `run(args)` that parses its own flags (clap);
//! this file only dispatches.

mod ci;
mod gen_hm3ds;
mod render_cmd;
mod scene_cmds;
mod table1;

const USAGE: &str = "usage: cargo xtask <command> [args]

commands:
  scene-info <FILE|--procedural SEED>        triangles, bounds, navigable area, islands
  geodesic <FILE|--procedural SEED> x1 y1 z1 x2 y2 z2
                                             geodesic distance and waypoints
  topdown <FILE|--procedural SEED> --out PNG navmesh, walls and an example shortest path
  render <FILE|--procedural SEED> --pose x,y,z,yaw --out PNG
                                             RGB, false-colour depth and mask side by side
  gen-hm3ds [--scenes DIR] --out DIR         HM3D-S episode datasets
  table1 [--models a,b] [--seeds K] [--preset cpu]
                                             train every (model, seed), one pooled row per model
  test                                       install what the tests need (as root), run them all
  ci                                         everything .ci/run checks";

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some((cmd, rest)) = args.split_first() else {
        println!("{USAGE}");
        return Ok(());
    };
    // clap wants the program name first
    let sub: Vec<String> = std::iter::once(format!("xtask {cmd}"))
        .chain(rest.iter().cloned())
        .collect();
    match cmd.as_str() {
        "scene-info" => scene_cmds::scene_info(&sub),
        "geodesic" => scene_cmds::geodesic(&sub),
        "topdown" => scene_cmds::topdown(&sub),
        "render" => render_cmd::run(&sub),
        "gen-hm3ds" => gen_hm3ds::run(&sub),
        "table1" => table1::run(&sub),
        "test" => ci::test(&sub),
        "ci" => ci::ci(&sub),
        "-h" | "--help" | "help" => {
            println!("{USAGE}");
            Ok(())
        }
        other => anyhow::bail!("unknown xtask command `{other}`\n{USAGE}"),
    }
}
