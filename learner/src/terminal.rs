//! The learner's stderr, shared by progress bars and log lines.
//!
//! On a terminal, a run shows a bar of its iterations, basis training one bar per
//! policy being made, and `report` an overall bar (runs done, ETA) above a labelled
//! bar per run in progress; log lines print above the bars instead of through them.
//! A bar goes when its work is done: the log line that follows says how it ended.
//! Anywhere else (a pipe, a file, a container's log) there are no bars and the same
//! progress goes to the log. `METAPOLICY_PROGRESS=never` turns the bars off on a
//! terminal too.
//!
//! stderr is one per process, so this is too: [`init`] once in `main`, before the
//! log subscriber, which writes through [`LogWriter`].

use std::io::Write;
use std::sync::OnceLock;
use std::time::Duration;

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressState, ProgressStyle};

/// The bars' owner, when bars are shown.
static BARS: OnceLock<Option<MultiProgress>> = OnceLock::new();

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
pub struct Bar(Option<ProgressBar>);

impl Bar {
    /// `style`'s template in indicatif's syntax; `{wide_bar}` takes the terminal's
    /// width that the rest leaves, so a bar stays one line.
    fn new(label: &str, len: u64, position: u64, style: Option<ProgressStyle>) -> Bar {
        Bar(bars().map(|m| {
            let bar = ProgressBar::new(len)
                .with_position(position)
                .with_prefix(label.to_string());
            if let Some(style) = style {
                bar.set_style(style.progress_chars("=> "));
            }
            let bar = m.add(bar);
            bar.tick();
            bar
        }))
    }

    /// A run's bar over its TRPO iterations, labelled e.g. `car_sd_meta seed 3`.
    pub fn iterations(label: &str, iterations: usize, done: usize) -> Bar {
        let style = ProgressStyle::with_template("{prefix} [{wide_bar}] {pos}/{len}  {msg}").ok();
        Bar::new(label, iterations as u64, done as u64, style)
    }

    /// A basis policy being made, over its training episodes.
    pub fn episodes(label: &str, episodes: usize) -> Bar {
        let style =
            ProgressStyle::with_template("{prefix} [{wide_bar}] {pos}/{len} episodes {elapsed}")
                .ok();
        Bar::new(label, episodes as u64, 0, style)
    }

    /// `report`'s bar over all its runs, `done` of `total` already finished. Its
    /// ETA is from the runs this process made (reused ones took no time), `?` until
    /// the first is done.
    pub fn runs(total: usize, done: usize) -> Bar {
        let reused = done as u64;
        let style = ProgressStyle::with_template(
            "{prefix} {elapsed_precise} [{wide_bar}] {pos}/{len} runs  ETA {runs_eta}",
        )
        .ok()
        .map(|s| {
            s.with_key(
                "runs_eta",
                move |state: &ProgressState, w: &mut dyn std::fmt::Write| {
                    let made = state.pos().saturating_sub(reused);
                    let left = state.len().unwrap_or(0).saturating_sub(state.pos());
                    let _ = match made {
                        0 if left > 0 => write!(w, "?"),
                        0 => write!(w, "0s"),
                        _ => {
                            let per_run = state.elapsed().as_secs_f64() / made as f64;
                            let secs = (per_run * left as f64).round() as u64;
                            write!(w, "{}", indicatif::HumanDuration(Duration::from_secs(secs)))
                        }
                    };
                },
            )
        });
        let bar = Bar::new("report", total as u64, done as u64, style);
        if let Some(b) = &bar.0 {
            // Its clock and ETA move while a long run holds the count still.
            b.enable_steady_tick(Duration::from_secs(1));
        }
        bar
    }

    /// Work done so far (iterations, episodes).
    pub fn set_position(&self, position: usize) {
        if let Some(b) = &self.0 {
            b.set_position(position as u64);
        }
    }

    /// One more done.
    pub fn inc(&self) {
        if let Some(b) = &self.0 {
            b.inc(1);
        }
    }

    /// The text after the count (e.g. the last iteration's return).
    pub fn set_message(&self, message: impl Into<std::borrow::Cow<'static, str>>) {
        if let Some(b) = &self.0 {
            b.set_message(message);
        }
    }
}

impl Drop for Bar {
    /// Taken off the screen (a finished bar would be erased by the next log line
    /// anyway: indicatif redraws only the bars it holds).
    fn drop(&mut self) {
        if let Some(b) = self.0.take() {
            b.finish_and_clear();
            if let Some(m) = bars() {
                m.remove(&b);
            }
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
