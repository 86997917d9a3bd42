//! Progress of long renders, behind the core's [`Progress`] trait: a bar on a terminal, and
//! otherwise a line on stderr every [`PERIOD`] (so that a render in a log, a pipe or a batch
//! job still shows it is alive and how far it got, without filling the log).

use std::io::IsTerminal;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};
use kasumi_core::Progress;

/// How often a progress line is printed when stderr is not a terminal; the environment
/// variable `KASUMI_PROGRESS_SECONDS` changes it (docs/cli.md).
pub const PERIOD: Duration = Duration::from_secs(10);

/// Progress lines for a stderr that is not a terminal.
struct Lines {
    what: String,
    start: Instant,
    period: Duration,
    /// When the last line was printed.
    last: Mutex<Instant>,
}

/// An indicatif bar (on a terminal) or periodic lines (elsewhere) fed by a renderer's
/// [`Progress::advance`] calls.
pub struct Bar {
    bar: ProgressBar,
    lines: Option<Lines>,
}

impl Bar {
    /// Progress labelled `what`: a bar when stderr is a terminal, else periodic lines.
    pub fn new(what: &str) -> Self {
        let terminal = std::io::stderr().is_terminal();
        let bar = if terminal { ProgressBar::new(0) } else { ProgressBar::hidden() };
        let style = ProgressStyle::with_template("{msg} [{bar:40}] {percent:>3}% {elapsed_precise} (eta {eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> ");
        bar.set_style(style);
        bar.set_message(what.to_owned());
        // Renders report from worker threads; redraw at a steady rate rather than per call.
        bar.enable_steady_tick(Duration::from_millis(200));
        let period = std::env::var("KASUMI_PROGRESS_SECONDS")
            .ok()
            .and_then(|s| s.trim().parse::<f64>().ok())
            .filter(|s| s.is_finite() && *s >= 0.0)
            .map_or(PERIOD, Duration::from_secs_f64);
        let start = Instant::now();
        let lines = (!terminal).then(|| Lines { what: what.to_owned(), start, period, last: Mutex::new(start) });
        Self { bar, lines }
    }

    /// Removes the bar from the terminal.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

/// `3d04h05m`, `1h02m03s`, `4m05s` or `6s`.
pub fn duration_text(seconds: f64) -> String {
    let s = seconds.max(0.0).round() as u64;
    match (s / 86_400, s / 3600 % 24, s / 60 % 60, s % 60) {
        (0, 0, 0, s) => format!("{s}s"),
        (0, 0, m, s) => format!("{m}m{s:02}s"),
        (0, h, m, s) => format!("{h}h{m:02}m{s:02}s"),
        (d, h, m, _) => format!("{d}d{h:02}h{m:02}m"),
    }
}

impl Progress for Bar {
    fn advance(&self, done: u64, total: u64) {
        if self.bar.length() != Some(total) {
            self.bar.set_length(total);
        }
        self.bar.set_position(done);
        let Some(lines) = &self.lines else { return };
        let now = Instant::now();
        let mut last = lines.last.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        if now.duration_since(*last) < lines.period || done >= total {
            return;
        }
        *last = now;
        let elapsed = now.duration_since(lines.start).as_secs_f64();
        let left = if done > 0 { elapsed * (total - done) as f64 / done as f64 } else { f64::NAN };
        let eta = if left.is_finite() { format!(", about {} left", duration_text(left)) } else { String::new() };
        eprintln!(
            "kasumi: {}: {:.0}% ({done} of {total}), {} elapsed{eta}",
            lines.what,
            100.0 * done as f64 / total.max(1) as f64,
            duration_text(elapsed)
        );
    }

    fn is_cancelled(&self) -> bool {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::duration_text;

    #[test]
    fn durations_read_as_hours_minutes_and_seconds() {
        assert_eq!(duration_text(5.4), "5s");
        assert_eq!(duration_text(245.0), "4m05s");
        assert_eq!(duration_text(3723.0), "1h02m03s");
        assert_eq!(duration_text(3.0 * 86_400.0 + 4.0 * 3600.0 + 300.0), "3d04h05m");
    }
}
