//! The learner's stderr, shared by progress bars and log lines.
//!
//! On a terminal, a run shows a bar of its iterations, basis training one bar per
//! policy being made, and `report` an overall bar (runs done, ETA) above a labelled
//! bar per run in progress; log lines print above the bars instead of through them.
//! Anywhere else (a pipe, a file, a container's log) there are no bars and the same
//! progress goes to the log. `METAPOLICY_PROGRESS=never` turns the bars off on a
//! terminal too.
//!
//! stderr is one per process, so this is too: [`init`] once in `main`, before the
//! log subscriber, which writes through [`LogWriter`].

use std::io::Write;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicUsize, Ordering};

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};

/// The bars' owner, when bars are shown.
static BARS: OnceLock<Option<MultiProgress>> = OnceLock::new();
/// Overall bars alive: while one is, a run's bar is cleared when the run ends
/// (the overall bar counts it) instead of staying on screen.
static OVERALL: AtomicUsize = AtomicUsize::new(0);

/// Decides once whether this process shows bars (stderr is a terminal and
/// `METAPOLICY_PROGRESS` is not `never`); returns whether it does.
pub fn init() -> bool {
    BARS.get_or_init(|| {
        let shown = std::io::IsTerminal::is_terminal(&std::io::stderr())
            && std::env::var("METAPOLICY_PROGRESS").as_deref() != Ok("never");
        shown.then(|| MultiProgress::with_draw_target(ProgressDrawTarget::stderr()))
    })
    .is_some()
}

fn bars() -> Option<&'static MultiProgress> {
    BARS.get().and_then(Option::as_ref)
}

/// Whether bars are shown (then per-iteration progress is logged at debug level).
pub fn shows_bars() -> bool {
    bars().is_some()
}

/// A progress bar, or nothing where bars are not shown.
pub struct Bar {
    bar: Option<ProgressBar>,
    /// Cleared when done (a run's bar under an overall bar) rather than left.
    clear_when_done: bool,
    overall: bool,
}

impl Bar {
    /// `template` in indicatif's syntax; `{wide_bar}` takes the terminal's width
    /// that the rest leaves, so a bar stays one line.
    fn new(label: &str, len: u64, position: u64, template: &str, overall: bool) -> Bar {
        let clear_when_done = !overall && OVERALL.load(Ordering::SeqCst) > 0;
        let bar = bars().map(|m| {
            let bar = ProgressBar::new(len)
                .with_position(position)
                .with_prefix(label.to_string());
            if let Ok(style) = ProgressStyle::with_template(template) {
                bar.set_style(style.progress_chars("=> "));
            }
            if overall {
                // Its rate is of this process's runs: without this, runs reused from
                // an earlier report would make the ETA far too short.
                bar.reset_eta();
            }
            let bar = m.add(bar);
            if overall {
                // Its clock and ETA move while a long run holds the count still.
                bar.enable_steady_tick(std::time::Duration::from_secs(1));
            }
            bar.tick();
            bar
        });
        if overall {
            OVERALL.fetch_add(1, Ordering::SeqCst);
        }
        Bar {
            bar,
            clear_when_done,
            overall,
        }
    }

    /// A run's bar over its TRPO iterations, labelled e.g. `car_sd_meta seed 3`.
    pub fn iterations(label: &str, iterations: usize, done: usize) -> Bar {
        Bar::new(
            label,
            iterations as u64,
            done as u64,
            "{prefix} [{wide_bar}] {pos}/{len}  {msg}",
            false,
        )
    }

    /// A basis policy being made, over its training episodes.
    pub fn episodes(label: &str, episodes: usize) -> Bar {
        Bar::new(
            label,
            episodes as u64,
            0,
            "{prefix} [{wide_bar}] {pos}/{len} episodes {elapsed}",
            false,
        )
    }

    /// `report`'s bar over all its runs, `done` of `total` already finished.
    pub fn runs(total: usize, done: usize) -> Bar {
        Bar::new(
            "report",
            total as u64,
            done as u64,
            "{prefix} {elapsed_precise} [{wide_bar}] {pos}/{len} runs  ETA {eta}",
            true,
        )
    }

    pub fn set_position(&self, position: usize) {
        if let Some(b) = &self.bar {
            b.set_position(position as u64);
        }
    }

    pub fn inc(&self) {
        if let Some(b) = &self.bar {
            b.inc(1);
        }
    }

    pub fn set_message(&self, message: impl Into<std::borrow::Cow<'static, str>>) {
        if let Some(b) = &self.bar {
            b.set_message(message);
        }
    }
}

impl Drop for Bar {
    fn drop(&mut self) {
        if let Some(b) = self.bar.take() {
            if self.clear_when_done {
                b.finish_and_clear();
            } else {
                b.abandon();
            }
            if let Some(m) = bars() {
                m.remove(&b);
            }
        }
        if self.overall {
            OVERALL.fetch_sub(1, Ordering::SeqCst);
        }
    }
}

/// The log subscriber's writer: each log line is written whole, with the bars
/// taken off the screen meanwhile and drawn again after.
#[derive(Clone, Copy, Default)]
pub struct LogWriter;

/// One log event's bytes, written out when the subscriber drops it.
pub struct LogLine(Vec<u8>);

impl Write for LogLine {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.extend_from_slice(buf);
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Drop for LogLine {
    fn drop(&mut self) {
        let line = std::mem::take(&mut self.0);
        let write = || {
            // A log line that cannot be written has nowhere else to go.
            let _ = std::io::stderr().lock().write_all(&line);
        };
        match bars() {
            Some(m) => m.suspend(write),
            None => write(),
        }
    }
}

impl<'a> tracing_subscriber::fmt::MakeWriter<'a> for LogWriter {
    type Writer = LogLine;

    fn make_writer(&'a self) -> LogLine {
        LogLine(Vec::with_capacity(256))
    }
}
