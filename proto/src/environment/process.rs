//! A server process a session started: its ready line read, its stdout drained,
//! stopped and reaped when the session ends, and killed by the kernel if this
//! process dies first. It runs in a process group of its own,
//! so a wrapper (`bash`, `uv run`, `xvfb-run`) and whatever the server started go
//! with it: SIGTERM first (the Python server then closes its environments), SIGKILL
//! after a grace period.

use std::io::{BufRead, BufReader};
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use metapolicy_common::{Error, Result};

use super::{LISTEN_VARIABLE, PARENT_VARIABLE, READY_PREFIX};

/// A server this session started; killed (and reaped) when dropped.
pub(super) struct ServerProcess {
    pub(super) child: Child,
}

impl ServerProcess {
    /// Starts `command` and waits for its ready line: the process and its address.
    pub(super) fn start(command: &[String], timeout: Duration) -> Result<(ServerProcess, String)> {
        let failed = |message: String| Error::Environment {
            message: format!("server command {command:?}: {message}"),
            lost: true,
        };
        let mut server = Command::new(&command[0]);
        server
            .args(&command[1..])
            .env(LISTEN_VARIABLE, "127.0.0.1:0")
            .env(PARENT_VARIABLE, std::process::id().to_string())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .process_group(0);
        let mut child = spawn_dying_with_this_process(server)
            .map_err(|e| failed(format!("cannot start it: {e}")))?;
        let stdout = child.stdout.take().expect("stdout is piped");
        let mut process = ServerProcess { child };
        // The ready line comes through a thread that then keeps reading, so a server
        // that prints more never blocks on a full pipe.
        let (ready_tx, ready) = mpsc::channel();
        let reader = std::thread::Builder::new().name("environment-stdout".into());
        let _ = reader.spawn(move || {
            let mut announced = false;
            let mut reader = BufReader::new(stdout);
            let mut bytes = Vec::new();
            loop {
                bytes.clear();
                // Raw lines: a print that is not UTF-8 must not stop the draining.
                match reader.read_until(b'\n', &mut bytes) {
                    Ok(0) | Err(_) => break,
                    Ok(_) => {}
                }
                let line = String::from_utf8_lossy(&bytes);
                let line = line.trim_end();
                match line.strip_prefix(READY_PREFIX) {
                    Some(address) if !announced => {
                        announced = true;
                        let _ = ready_tx.send(address.trim().to_string());
                    }
                    _ => tracing::debug!(target: "environment", "{line}"),
                }
            }
        });
        // A server may take minutes to start: a stop is honoured meanwhile (the
        // process is then stopped as it is dropped).
        match metapolicy_common::interrupt::recv_timeout(&ready, timeout, "starting a server")? {
            Ok(address) => Ok((process, address)),
            Err(mpsc::RecvTimeoutError::Timeout) => {
                process.kill();
                Err(failed(format!(
                    "printed no '{READY_PREFIX}HOST:PORT' line within {:.1} s",
                    timeout.as_secs_f64()
                )))
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                // Its stdout closed: it exited, or closed stdout and runs on.
                let status = process.stop();
                Err(failed(format!(
                    "closed its output ({status}) before it listened (its stderr is above)"
                )))
            }
        }
    }

    /// Kills the process group at once (a hung server).
    pub(super) fn kill(&mut self) {
        self.signal_group(libc::SIGKILL);
        let _ = self.child.wait();
    }

    /// SIGTERM to the group, SIGKILL if it has not exited within the grace period;
    /// says how it ended.
    fn stop(&mut self) -> String {
        if let Ok(Some(status)) = self.child.try_wait() {
            self.signal_group(libc::SIGKILL);
            return status.to_string();
        }
        self.signal_group(libc::SIGTERM);
        let deadline = Instant::now() + STOP_GRACE;
        while Instant::now() < deadline {
            if let Ok(Some(status)) = self.child.try_wait() {
                // Anything it left in its group goes too.
                self.signal_group(libc::SIGKILL);
                return status.to_string();
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        self.kill();
        "killed after it ignored SIGTERM".into()
    }

    fn signal_group(&self, signal: libc::c_int) {
        // The group id is the child's pid (process_group(0)); a group already gone
        // gives ESRCH, which is fine.
        if let Ok(pid) = libc::pid_t::try_from(self.child.id()) {
            // SAFETY: kill(2) with a negative pid signals that process group; no memory
            // is involved.
            unsafe {
                libc::kill(-pid, signal);
            }
        }
    }
}

/// Starts `command` so that the kernel kills it (SIGKILL) when this process dies,
/// however it dies: a SIGKILLed learner or worker leaves no server behind (a
/// wrapper's own children, re-parented then, see that as the Python server does).
/// `PR_SET_PDEATHSIG` fires when the *thread* that forked exits, so every server is
/// forked by one thread that lives as long as the process.
fn spawn_dying_with_this_process(mut command: Command) -> std::io::Result<Child> {
    type Request = (Command, mpsc::Sender<std::io::Result<Child>>);
    static SPAWNER: std::sync::OnceLock<std::sync::Mutex<mpsc::Sender<Request>>> =
        std::sync::OnceLock::new();
    let parent = std::process::id();
    // SAFETY: between fork and exec only async-signal-safe calls (prctl, getppid,
    // _exit), touching no memory of the parent's.
    unsafe {
        command.pre_exec(move || {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
            // The parent died before prctl took effect: nothing would kill us later.
            if libc::getppid() as u32 != parent {
                libc::_exit(1);
            }
            Ok(())
        });
    }
    let spawner = SPAWNER.get_or_init(|| {
        let (tx, requests) = mpsc::channel::<Request>();
        let _ = std::thread::Builder::new()
            .name("environment-spawner".into())
            .spawn(move || {
                for (mut command, reply) in requests {
                    let _ = reply.send(command.spawn());
                }
            });
        std::sync::Mutex::new(tx)
    });
    let (reply, child) = mpsc::channel();
    let sent = spawner
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .send((command, reply));
    let gone = || std::io::Error::other("the thread that starts servers is gone");
    sent.map_err(|_| gone())?;
    child.recv().map_err(|_| gone())?
}

/// How long a server has to exit after SIGTERM (its environments' close()).
const STOP_GRACE: Duration = Duration::from_secs(2);

impl Drop for ServerProcess {
    fn drop(&mut self) {
        self.stop();
    }
}
