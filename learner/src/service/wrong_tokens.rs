//! Wrong-token attempts, per address: after `ALLOWED` in a window of `WINDOW` an
//! address's wrong tokens are refused slowly until the window ends, and the log gets
//! one line per address per window, whatever the flood. The table is bounded.

use std::collections::HashMap;
use std::net::IpAddr;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Wrong tokens an address may present per window before it is throttled.
pub const ALLOWED: u32 = 10;
/// The window.
pub const WINDOW: Duration = Duration::from_secs(10);
/// Addresses remembered at once (the oldest windows are forgotten first).
const MAX_ADDRESSES: usize = 4096;

/// What to do with an attempt from an address.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// At once, and recorded.
    Check,
    /// Too many wrong tokens from there lately: refuse slowly, without a log line.
    Throttle,
}

/// One address's window.
struct Window {
    started: Instant,
    wrong: u32,
    logged: bool,
}

/// Wrong-token attempts by address.
#[derive(Default)]
pub struct WrongTokens {
    windows: Mutex<HashMap<IpAddr, Window>>,
}

impl WrongTokens {
    /// Records a wrong token from `ip` (one lock for the check and the count, so
    /// parallel attempts cannot all pass as fresh); returns how to refuse it, whether
    /// to log it (the first of its window) and how many came in the window.
    pub fn record(&self, ip: IpAddr) -> (Verdict, bool, u32) {
        let mut windows = self.windows.lock().unwrap_or_else(|p| p.into_inner());
        if windows.len() >= MAX_ADDRESSES && !windows.contains_key(&ip) {
            windows.retain(|_, w| w.started.elapsed() < WINDOW);
            if windows.len() >= MAX_ADDRESSES {
                // Still full of fresh windows: forget the oldest.
                if let Some(oldest) = windows
                    .iter()
                    .min_by_key(|(_, w)| w.started)
                    .map(|(ip, _)| *ip)
                {
                    windows.remove(&oldest);
                }
            }
        }
        let w = windows.entry(ip).or_insert(Window {
            started: Instant::now(),
            wrong: 0,
            logged: false,
        });
        if w.started.elapsed() >= WINDOW {
            *w = Window {
                started: Instant::now(),
                wrong: 0,
                logged: false,
            };
        }
        w.wrong = w.wrong.saturating_add(1);
        let verdict = if w.wrong > ALLOWED {
            Verdict::Throttle
        } else {
            Verdict::Check
        };
        let log = !w.logged;
        w.logged = true;
        (verdict, log, w.wrong)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_address_is_throttled_after_its_allowance_and_logged_once() {
        let t = WrongTokens::default();
        let a: IpAddr = "10.0.0.1".parse().unwrap();
        let b: IpAddr = "10.0.0.2".parse().unwrap();
        let mut logged = 0;
        for _ in 0..ALLOWED {
            let (verdict, log, _) = t.record(a);
            assert_eq!(verdict, Verdict::Check);
            logged += usize::from(log);
        }
        assert_eq!(logged, 1);
        assert_eq!(t.record(a).0, Verdict::Throttle);
        assert_eq!(
            t.record(b).0,
            Verdict::Check,
            "other addresses are not affected"
        );
    }

    #[test]
    fn the_table_stays_bounded() {
        let t = WrongTokens::default();
        for i in 0..(MAX_ADDRESSES as u32 + 100) {
            t.record(IpAddr::from(i.to_be_bytes()));
        }
        assert!(t.windows.lock().unwrap().len() <= MAX_ADDRESSES);
    }
}
