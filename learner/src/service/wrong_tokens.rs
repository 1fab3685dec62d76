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
    /// How a wrong token from `ip` is refused.
    pub fn verdict(&self, ip: IpAddr) -> Verdict {
        let windows = self.windows.lock().unwrap_or_else(|p| p.into_inner());
        match windows.get(&ip) {
            Some(w) if w.started.elapsed() < WINDOW && w.wrong >= ALLOWED => Verdict::Throttle,
            _ => Verdict::Check,
        }
    }

    /// Records a wrong token from `ip`; returns whether to log it (the first of its
    /// window) and how many came in the window.
    pub fn record(&self, ip: IpAddr) -> (bool, u32) {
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
        w.wrong += 1;
        let log = !w.logged;
        w.logged = true;
        (log, w.wrong)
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
            assert_eq!(t.verdict(a), Verdict::Check);
            logged += usize::from(t.record(a).0);
        }
        assert_eq!(logged, 1);
        assert_eq!(t.verdict(a), Verdict::Throttle);
        assert_eq!(
            t.verdict(b),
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
