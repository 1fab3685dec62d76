//! A server process a session started: its ready line read, its stdout drained,
//! killed and reaped when the session ends.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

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
        let mut child = Command::new(&command[0])
            .args(&command[1..])
            .env(LISTEN_VARIABLE, "127.0.0.1:0")
            .env(PARENT_VARIABLE, std::process::id().to_string())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|e| failed(format!("cannot start it: {e}")))?;
        let stdout = child.stdout.take().expect("stdout is piped");
        let mut process = ServerProcess { child };
        // The ready line comes through a thread that then keeps reading, so a server
        // that prints more never blocks on a full pipe.
        let (ready_tx, ready) = mpsc::channel();
        let reader = std::thread::Builder::new().name("environment-stdout".into());
        let _ = reader.spawn(move || {
            let mut announced = false;
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                match line.strip_prefix(READY_PREFIX) {
                    Some(address) if !announced => {
                        announced = true;
                        let _ = ready_tx.send(address.trim().to_string());
                    }
                    _ => tracing::debug!(target: "environment", "{line}"),
                }
            }
        });
        match ready.recv_timeout(timeout) {
            Ok(address) => Ok((process, address)),
            Err(mpsc::RecvTimeoutError::Timeout) => {
                process.kill();
                Err(failed(format!(
                    "printed no '{READY_PREFIX}HOST:PORT' line within {:.1} s",
                    timeout.as_secs_f64()
                )))
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                let status = process
                    .child
                    .wait()
                    .map_or("unknown".into(), |s| s.to_string());
                Err(failed(format!(
                    "exited ({status}) before it listened (its stderr is above)"
                )))
            }
        }
    }

    pub(super) fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for ServerProcess {
    fn drop(&mut self) {
        self.kill();
    }
}
