//! The subcommands of the `kasumi` binary, one module each, and what they share.
//!
//! Each module defines a `#[derive(clap::Args)]` struct, a `run(Args) -> anyhow::Result<()>`
//! and a `SUBCOMMAND` built with [`subcommand!`]; `main.rs` lists the `SUBCOMMAND`s. Running
//! `kasumi` with no subcommand opens the viewer ([`view`]).

pub mod bench;
pub mod compare;
pub mod compositing;
pub mod export;
pub mod paths;
pub mod progress;
pub mod render;
pub mod row;
pub mod stats;
pub mod study;
pub mod table;
pub mod tiles;
pub mod view;

use std::ffi::OsString;

use anyhow::Result;
use clap::{ArgMatches, Command};

/// One subcommand: its name, its clap definition and what runs it.
pub struct Subcommand {
    /// The word after `kasumi`.
    pub name: &'static str,
    /// The clap command with the subcommand's arguments.
    pub command: fn() -> Command,
    /// Parses the matches into the subcommand's arguments and runs it.
    pub run: fn(&ArgMatches) -> Result<()>,
}

/// `subcommand!("name", Args, run)`: a [`Subcommand`] whose arguments are the `clap::Args`
/// struct `Args` (its doc comment is the help text) and which calls `run(Args)`.
macro_rules! subcommand {
    ($name:literal, $args:ty, $run:path) => {
        $crate::cli::Subcommand {
            name: $name,
            command: || <$args as clap::Args>::augment_args(clap::Command::new($name)),
            run: |m| $run(<$args as clap::FromArgMatches>::from_arg_matches(m)?),
        }
    };
}
pub(crate) use subcommand;

/// Parses `args` (the program name first) and runs the chosen subcommand, or the viewer on the
/// default scene when none is given. Usage errors and `--help` exit through clap.
pub fn dispatch(subcommands: &[Subcommand], args: impl IntoIterator<Item = OsString>) -> Result<()> {
    let app = Command::new("kasumi")
        .version(env!("CARGO_PKG_VERSION"))
        .about(
            "Volume renderer for clouds, lightning and fire: voxel splats lit through shadow buffers \
             (Ota et al. 2002), and a reference ray marcher of the same model.\n\n\
             Without a subcommand, opens the viewer on the embedded default scene.",
        )
        .subcommands(subcommands.iter().map(|s| (s.command)()));
    let matches = app.get_matches_from(args);
    match matches.subcommand() {
        Some((name, m)) => {
            let s = subcommands
                .iter()
                .find(|s| s.name == name)
                .ok_or_else(|| anyhow::anyhow!("unknown subcommand {name}"))?;
            (s.run)(m)
        }
        None => view::run(view::Args::default()),
    }
}
