//! The `kasumi` command line (docs/cli.md); without a subcommand it opens the viewer on the
//! embedded default scene.
//!
//! - `render`: a scene file to PNG or EXR, by the splat method (GPU or CPU) or the reference.
//! - `compare`: the metrics (relL2, PSNR, FLIP) of one image against another.
//! - `export`: a scene as a Mitsuba 3 scene file.
//! - `table`: the paper's Table 1, splat against reference.
//! - `bench`: the splat pipeline's speed over particle counts and an orbit of views.
//! - `study`: speed against accuracy, charted, for a user's scene.
//! - `view`: the interactive viewer.

mod cli;

use std::process::ExitCode;

/// Every subcommand, in the order `kasumi --help` lists them. To add one (`kasumi table`,
/// `kasumi export`, …): write `src/cli/NAME.rs` with a `#[derive(clap::Args)]` struct and a
/// `run(Args) -> anyhow::Result<()>`, declare the module in `src/cli/mod.rs`, end the module
/// with `pub const SUBCOMMAND: Subcommand = subcommand!("NAME", Args, run);` and add one
/// line here.
const SUBCOMMANDS: &[cli::Subcommand] = &[
    cli::render::SUBCOMMAND,
    cli::compare::SUBCOMMAND,
    cli::export::SUBCOMMAND,
    cli::table::SUBCOMMAND,
    cli::bench::SUBCOMMAND,
    cli::study::SUBCOMMAND,
    cli::view::SUBCOMMAND,
];

fn main() -> ExitCode {
    match cli::dispatch(SUBCOMMANDS, std::env::args_os()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // `compare --fail-above` measured too large an error: a verdict, with its own status.
            if let Some(above) = e.downcast_ref::<cli::compare::AboveThreshold>() {
                eprintln!("kasumi: {above}");
                return ExitCode::from(cli::compare::AboveThreshold::EXIT_CODE);
            }
            eprintln!("kasumi: error: {}", message(&e));
            ExitCode::FAILURE
        }
    }
}

/// The error and its causes joined by ": ", leaving out a cause whose text an outer message
/// already contains (many errors print their source themselves).
fn message(e: &anyhow::Error) -> String {
    let mut text = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !text.contains(&c) {
            text = format!("{text}: {c}");
        }
    }
    text
}
