//! `trainer`: train a SocialNav policy (see the library half for the run loop).

mod cli;

use clap::Parser;

fn main() -> anyhow::Result<()> {
    cli::run_cli(cli::Cli::parse())
}
