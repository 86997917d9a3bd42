//! Progress of long renders, behind the core's [`Progress`] trait: a bar on a terminal, and
//! otherwise a line on stderr every [`PERIOD`] (so that a render in a log, a pipe or a batch
//! job still shows it is alive and how far it got, without filling the log). A render of
//! several stages (the splat method) names each as it starts, and a stage that reports no
//! units (merging, a GPU composite) still gets a line every period with its time.

use std::io::IsTerminal;
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};
use kasumi_core::Progress;

/// How often a progress line is printed when stderr is not a terminal; the environment
/// variable `KASUMI_PROGRESS_SECONDS` changes it (docs/cli.md).
pub const PERIOD: Duration = Duration::from_secs(10);

/// What the next progress line says.
struct LineState {
    what: String,
    stage: Option<String>,
    /// When the render, or its current stage, started.
    start: Instant,
    done: u64,
    total: u64,
    /// When the last line was printed.
    last: Instant,
}

impl LineState {
    fn print(&mut self, now: Instant) {
        self.last = now;
        let elapsed = now.duration_since(self.start).as_secs_f64();
        let what = match &self.stage {
            Some(stage) => format!("{}: {stage}", self.what),
            None => self.what.clone(),
        };
        if self.total == 0 {
            eprintln!("kasumi: {what}: {} elapsed", duration_text(elapsed));
            return;
        }
        let (done, total) = (self.done, self.total);
        let left = if done > 0 { elapsed * (total - done.min(total)) as f64 / done as f64 } else { f64::NAN };
        let eta = if left.is_finite() { format!(", about {} left", duration_text(left)) } else { String::new() };
        eprintln!(
            "kasumi: {what}: {:.0}% ({done} of {total}), {} elapsed{eta}",
            100.0 * done as f64 / total as f64,
            duration_text(elapsed)
        );
    }
}

/// Progress lines for a stderr that is not a terminal, and the thread that prints one when a
/// period passes without any.
struct Lines {
    state: Arc<Mutex<LineState>>,
    period: Duration,
    stop: mpsc::Sender<()>,
    heartbeat: Option<JoinHandle<()>>,
}

impl Lines {
    fn new(what: &str, period: Duration) -> Self {
        let now = Instant::now();
        let state = Arc::new(Mutex::new(LineState {
            what: what.to_owned(),
            stage: None,
            start: now,
            done: 0,
            total: 0,
            last: now,
        }));
        let (stop, stopped) = mpsc::channel::<()>();
        // At least a second between heartbeats, even when every advance prints a line.
        let beat = period.max(Duration::from_secs(1));
        let shared = Arc::clone(&state);
        let heartbeat = std::thread::spawn(move || {
            while let Err(RecvTimeoutError::Timeout) = stopped.recv_timeout(beat) {
                let mut s = shared.lock().unwrap_or_else(PoisonError::into_inner);
                let now = Instant::now();
                // A stage whose units are all done is ending: the next stage's lines follow.
                let ending = s.total > 0 && s.done >= s.total;
                if now.duration_since(s.last) >= beat && !ending {
                    s.print(now);
                }
            }
        });
        Self { state, period, stop, heartbeat: Some(heartbeat) }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, LineState> {
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }

    fn end(&mut self) {
        // A send fails only when the thread has already ended.
        let _ = self.stop.send(());
        if let Some(h) = self.heartbeat.take() {
            let _ = h.join();
        }
    }
}

impl Drop for Lines {
    fn drop(&mut self) {
        self.end();
    }
}

/// An indicatif bar (on a terminal) or periodic lines (elsewhere) fed by a renderer's
/// [`Progress::advance`] and [`Progress::stage`] calls.
pub struct Bar {
    what: String,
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
        let lines = (!terminal).then(|| Lines::new(what, period));
        Self { what: what.to_owned(), bar, lines }
    }

    /// Removes the bar from the terminal and stops the lines.
    pub fn finish(&mut self) {
        self.bar.finish_and_clear();
        if let Some(lines) = &mut self.lines {
            lines.end();
        }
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
        let mut s = lines.lock();
        (s.done, s.total) = (done, total);
        let now = Instant::now();
        if now.duration_since(s.last) >= lines.period && done < total {
            s.print(now);
        }
    }

    fn is_cancelled(&self) -> bool {
        false
    }

    fn stage(&self, name: &str) {
        self.bar.set_message(format!("{}: {name}", self.what));
        self.bar.set_length(0);
        self.bar.set_position(0);
        self.bar.reset_elapsed();
        let Some(lines) = &self.lines else { return };
        let mut s = lines.lock();
        let now = Instant::now();
        // No line yet: a stage gets one when it has run a period (short renders stay quiet).
        (s.stage, s.start, s.done, s.total, s.last) = (Some(name.to_owned()), now, 0, 0, now);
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
