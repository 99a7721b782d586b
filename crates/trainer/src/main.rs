//! `trainer`: train a SocialNav policy (see the library half for the run loop).

use clap::Parser;

fn main() -> anyhow::Result<()> {
    trainer::run_cli(trainer::Cli::parse())
}
