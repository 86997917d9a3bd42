//! A terminal progress bar for long renders, behind the core's [`Progress`] trait.
//!
//! The bar draws on stderr only when stderr is a terminal, so logs, pipes and tests stay clean.

use std::io::IsTerminal;
use std::time::Duration;

use indicatif::{ProgressBar, ProgressStyle};
use kasumi_core::progress::Progress;

/// An indicatif bar fed by a renderer's [`Progress::advance`] calls.
pub struct Bar {
    bar: ProgressBar,
}

impl Bar {
    /// A bar labelled `what`, hidden when stderr is not a terminal.
    pub fn new(what: &str) -> Self {
        let bar = if std::io::stderr().is_terminal() { ProgressBar::new(0) } else { ProgressBar::hidden() };
        let style = ProgressStyle::with_template("{msg} [{bar:40}] {percent:>3}% {elapsed_precise} (eta {eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> ");
        bar.set_style(style);
        bar.set_message(what.to_owned());
        // Renders report from worker threads; redraw at a steady rate rather than per call.
        bar.enable_steady_tick(Duration::from_millis(200));
        Self { bar }
    }

    /// Removes the bar from the terminal.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

impl Progress for Bar {
    fn advance(&self, done: u64, total: u64) {
        if self.bar.length() != Some(total) {
            self.bar.set_length(total);
        }
        self.bar.set_position(done);
    }

    fn is_cancelled(&self) -> bool {
        false
    }
}
