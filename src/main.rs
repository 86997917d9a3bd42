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

/// A reader that closes the pipe early (`kasumi compare A B | head -1`) makes `println!`
/// panic; end as a program stopped by SIGPIPE does instead, without a panic message, after
/// removing the temporary files of writes in progress. Other panics keep the default report.
fn quiet_on_broken_pipe() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let payload = info.payload();
        let message = payload
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| payload.downcast_ref::<&str>().copied())
            .unwrap_or_default();
        if message.starts_with("failed printing to stdout") && message.contains("Broken pipe") {
            kasumi_core::io::image_io::remove_temporary_files();
            std::process::exit(BROKEN_PIPE);
        }
        default(info);
    }));
}

/// Exit status of a run ended by SIGINT or SIGTERM (128 + SIGINT, what shells report for ^C).
const INTERRUPTED: u8 = 130;

/// Exit status when the reader of standard output went away (128 + SIGPIPE, what shells
/// report for a program that a closed pipe stopped).
const BROKEN_PIPE: i32 = 141;

fn main() -> ExitCode {
    private_runtime_dir();
    quiet_on_broken_pipe();
    // An interrupted run removes the temporary files of its writes in progress, so that it
    // leaves no `.NAME.PID-N.tmp` behind; the destinations keep their old contents.
    if let Err(e) = ctrlc::set_handler(|| {
        kasumi_core::io::image_io::remove_temporary_files();
        eprintln!("kasumi: interrupted");
        std::process::exit(i32::from(INTERRUPTED));
    }) {
        eprintln!(
            "kasumi: warning: cannot handle SIGINT and SIGTERM ({e}): an interrupted write may leave a .tmp file"
        );
    }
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

/// Runs kasumi again in place of this process with `XDG_RUNTIME_DIR` set to a private folder,
/// when it is unset or not an absolute path to a folder.
///
/// Without it the Wayland client library, which the Vulkan loader and drivers open while wgpu
/// looks for an adapter, prints "error: XDG_RUNTIME_DIR is invalid or not set in the
/// environment." on stderr (twice, even when the render succeeds). Changing this process's
/// environment needs `std::env::set_var`, which is `unsafe` (other threads may read the
/// environment) and the workspace denies unsafe code; `exec` starts the same program, with the
/// same process id, arguments and standard streams, in an environment set before it runs. The
/// folder is `kasumi-runtime-UID` in the temporary folder, made with mode 0700 and used only if
/// it is a folder this user owns that no one else can enter. Nothing is changed when any step
/// fails: the message is only noise.
#[cfg(unix)]
fn private_runtime_dir() {
    use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
    use std::os::unix::process::CommandExt;
    use std::path::Path;

    const VAR: &str = "XDG_RUNTIME_DIR";
    if std::env::var_os(VAR).is_some_and(|d| Path::new(&d).is_absolute() && Path::new(&d).is_dir()) {
        return;
    }
    // The user id, from a file this process owns (no libc call, which would need unsafe code).
    let Ok(uid) = std::fs::metadata("/proc/self").map(|m| m.uid()) else { return };
    let dir = std::env::temp_dir().join(format!("kasumi-runtime-{uid}"));
    let _ = std::fs::DirBuilder::new().mode(0o700).create(&dir);
    let private = std::fs::symlink_metadata(&dir)
        .is_ok_and(|m| m.is_dir() && m.uid() == uid && m.permissions().mode() & 0o077 == 0);
    let (Ok(exe), true) = (std::env::current_exe(), private && dir.is_absolute()) else { return };
    let mut args = std::env::args_os();
    let arg0 = args.next().unwrap_or_else(|| exe.clone().into_os_string());
    // `exec` returns only when it failed; the run then goes on as it is.
    let _ = std::process::Command::new(exe).arg0(arg0).args(args).env(VAR, &dir).exec();
}

/// Only Unix has `XDG_RUNTIME_DIR` and `exec`.
#[cfg(not(unix))]
fn private_runtime_dir() {}
