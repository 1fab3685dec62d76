//! Helpers for the end-to-end tests: finding the real `learner` and `worker` binaries
//! and running them.
//!
//! `cargo test --workspace` builds both binaries (the learner and worker packages
//! have integration tests of their own, which makes cargo build them) next to this
//! crate's test executables, in `target/<profile>/`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub mod docker;

/// The path of a workspace binary (`learner` or `worker`) of the current profile.
pub fn binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test> -> target/<profile>/<name>
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target directory");
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} is missing: run the tests with `cargo test --workspace --release`, which builds it",
        path.display()
    );
    path
}

/// The workspace root (configs live in `configs/`).
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf()
}

/// Runs a binary with arguments and returns its output.
pub fn run(name: &str, args: &[&str]) -> Output {
    Command::new(binary(name))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("spawning the binary")
}

/// Runs a binary, asserting success, and returns its stdout.
pub fn run_ok(name: &str, args: &[&str]) -> String {
    let out = run(name, args);
    assert!(
        out.status.success(),
        "{name} {args:?} failed: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("utf-8 output")
}

/// Runs `learner train-basis` on `configs/<config>` into `out`.
pub fn train_basis(config: &str, out: &Path) {
    let cfg = workspace().join("configs").join(config);
    run_ok(
        "learner",
        &[
            "train-basis",
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
    );
}

/// The Car-SD basis policies of `configs/car_sd.toml`, trained once per test process
/// into a directory that lives as long as it.
pub fn car_sd_basis() -> &'static Path {
    static DIR: std::sync::OnceLock<tempfile::TempDir> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().expect("temp dir");
        train_basis("car_sd.toml", dir.path());
        dir
    })
    .path()
}

/// `learner report --config suite --out out extra...`, its log `out`'s name + `.log`
/// in `dir`.
pub fn spawn_report(dir: &Path, suite: &Path, out: &Path, extra: &[&str]) -> Reaped {
    let mut args = vec![
        "report",
        "--config",
        suite.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let log = dir.join(format!(
        "{}.log",
        out.file_name().unwrap().to_string_lossy()
    ));
    Reaped::spawn("learner", &args, &[], &log)
}

/// Asserts two run directories hold the same run: progress.csv (less its times) and
/// the final parameters, bit for bit.
pub fn assert_same_run(run: &Path, reference: &Path) {
    assert_eq!(
        progress_without_time(run),
        progress_without_time(reference),
        "{} vs {}",
        run.display(),
        reference.display()
    );
    assert_eq!(
        final_parameters(run),
        final_parameters(reference),
        "{} vs {}",
        run.display(),
        reference.display()
    );
}

/// A Car-SD meta-policy config using the pre-trained basis policies, with `train`
/// lines appended to its `[train]` section (batch_size 1000 unless they set it),
/// writing its run to `run_dir`.
pub fn car_sd_meta_config(
    dir: &Path,
    name: &str,
    seed: u64,
    train: &str,
    run_dir: &Path,
) -> PathBuf {
    let basis = car_sd_basis();
    let batch = if train.contains("batch_size") {
        ""
    } else {
        "batch_size = 1000\n"
    };
    let text = format!(
        "seed = {seed}\n[domain]\nkind = \"car-sd\"\nslip = [0.0, 0.05]\nsteer_bias_deg = 30.0\n\n[basis]\nfiles = [{:?}, {:?}]\n\n[train]\npolicy = \"meta\"\n{batch}{train}\n\n[run]\ndir = {:?}\n",
        basis.join("car-sd-d1.policy.json"),
        basis.join("car-sd-d2.policy.json"),
        run_dir,
    );
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).expect("writing a config");
    path
}

/// progress.csv without the time columns (Time, ItrTime, SamplesPerSecond).
pub fn progress_without_time(run_dir: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(run_dir.join("progress.csv")).expect("progress.csv");
    text.lines()
        .map(|l| l.split(',').take(13).collect::<Vec<_>>().join(","))
        .collect()
}

/// The final policy's parameters.
pub fn final_parameters(run_dir: &Path) -> Vec<f64> {
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run_dir.join("policy.json")).expect("policy.json"))
            .unwrap();
    v["policy"]["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// FNV-1a, 64 bits (stable across platforms and releases), for pinning results.
pub use metapolicy_common::files::fnv1a;

/// A port on 127.0.0.1 that was free a moment ago.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .expect("binding a port")
        .local_addr()
        .expect("local address")
        .port()
}

/// A spawned binary that is killed when dropped, so a failing test leaves nothing
/// running; its stderr goes to `log`.
pub struct Reaped {
    pub child: std::process::Child,
    pub log: PathBuf,
}

impl Reaped {
    /// Spawns `name` with `args`, stderr into `log`, RUST_LOG=info unless `env` sets it.
    pub fn spawn(name: &str, args: &[&str], env: &[(&str, &str)], log: &Path) -> Reaped {
        Reaped::spawn_wrapped(&[], name, args, env, log)
    }

    /// Spawns `name` under `wrapper` (e.g. `["prlimit", "--nofile=1024:1024"]`; none
    /// when empty), the same way as [`Reaped::spawn`].
    pub fn spawn_wrapped(
        wrapper: &[&str],
        name: &str,
        args: &[&str],
        env: &[(&str, &str)],
        log: &Path,
    ) -> Reaped {
        let file = std::fs::File::create(log).expect("creating a log file");
        let mut command = match wrapper.split_first() {
            Some((program, rest)) => {
                let mut c = Command::new(program);
                c.args(rest).arg(binary(name));
                c
            }
            None => Command::new(binary(name)),
        };
        command
            .args(args)
            .env("RUST_LOG", "info")
            .env_remove("METAPOLICY_TOKEN")
            .stdout(std::process::Stdio::null())
            .stderr(file);
        for (k, v) in env {
            command.env(k, v);
        }
        Reaped {
            child: command.spawn().expect("spawning a binary"),
            log: log.to_path_buf(),
        }
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Sends a signal (`libc` names: "KILL", "TERM", "STOP", "CONT").
    pub fn signal(&self, signal: &str) {
        let status = Command::new("kill")
            .args([format!("-{signal}"), self.pid().to_string()])
            .status()
            .expect("running kill");
        assert!(status.success(), "kill -{signal} {}", self.pid());
    }

    /// What it wrote to stderr so far.
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// Whether it is still running.
    pub fn running(&mut self) -> bool {
        self.child.try_wait().expect("try_wait").is_none()
    }

    /// Waits for it to exit, failing the test (with its log) after `timeout`.
    pub fn wait(&mut self, timeout: std::time::Duration) -> std::process::ExitStatus {
        let deadline = std::time::Instant::now() + timeout;
        loop {
            if let Some(status) = self.child.try_wait().expect("try_wait") {
                return status;
            }
            if std::time::Instant::now() > deadline {
                let log = self.log_text();
                let tail: String = log
                    .lines()
                    .rev()
                    .take(30)
                    .collect::<Vec<_>>()
                    .into_iter()
                    .rev()
                    .collect::<Vec<_>>()
                    .join("\n");
                panic!(
                    "{} did not exit within {timeout:?}; its log ends:\n{tail}",
                    self.log.display()
                );
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
    }

    /// Peak resident memory (VmHWM) in KiB, while it runs.
    pub fn peak_rss_kib(&self) -> Option<u64> {
        let status = std::fs::read_to_string(format!("/proc/{}/status", self.pid())).ok()?;
        status
            .lines()
            .find_map(|l| l.strip_prefix("VmHWM:"))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
    }
}

impl Drop for Reaped {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Appends lines to a config file (a `[service]` section, say).
pub fn append(config: &Path, lines: &str) {
    let mut text = std::fs::read_to_string(config).expect("reading a config");
    text.push('\n');
    text.push_str(lines);
    text.push('\n');
    std::fs::write(config, text).expect("writing a config");
}

/// `METHOD path` over HTTP/1.1 to `addr` (the learner's /metrics): the status code
/// and the body, or `None` when nothing answers.
pub fn http(addr: &str, method: &str, path: &str) -> Option<(u16, String)> {
    use std::io::{Read, Write};
    let mut c = std::net::TcpStream::connect(addr).ok()?;
    c.set_read_timeout(Some(std::time::Duration::from_secs(10)))
        .ok()?;
    write!(
        c,
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
    )
    .ok()?;
    let mut text = String::new();
    c.read_to_string(&mut text).ok()?;
    let status = text.split(' ').nth(1)?.parse().ok()?;
    let body = text.split_once("\r\n\r\n")?.1.to_string();
    Some((status, body))
}

/// The value of metric `name`'s one sample in a Prometheus scrape.
pub fn metric_sample(scrape: &str, name: &str) -> Option<f64> {
    scrape
        .lines()
        .find(|l| l.starts_with(&format!("{name}{{")))?
        .rsplit(' ')
        .next()?
        .parse()
        .ok()
}

/// Writes `dir/suite.toml`: a report suite of one experiment, `name`, whose config
/// is `dir/<name>.toml`, over `seeds` seeds.
pub fn one_experiment_suite(dir: &Path, name: &str, seeds: u64) -> PathBuf {
    let path = dir.join("suite.toml");
    std::fs::write(
        &path,
        format!("seeds = {seeds}\n[[experiment]]\nname = \"{name}\"\nconfig = \"{name}.toml\"\n"),
    )
    .expect("writing a suite");
    path
}

/// `python` (the venv of [`metapolicy_env_python`]) with highway-env installed too,
/// for the worked example; `None`, with the reason printed, when pip cannot install
/// it (the other Python tests do not need it, so they still run).
pub fn with_highway_env(python: &Path) -> Option<PathBuf> {
    static HIGHWAY: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let package = format!("{}[highway]", workspace().join("python").display());
    let installed = *HIGHWAY.get_or_init(|| {
        Command::new(python)
            .args(["-m", "pip", "install", "-q", "--disable-pip-version-check"])
            .arg(&package)
            .status()
            .is_ok_and(|s| s.success())
    });
    if !installed {
        eprintln!("SKIPPED: pip could not install {package}");
        return None;
    }
    Some(python.to_path_buf())
}

/// A Python venv with `python/` (metapolicy_env and its test extras) and rliable
/// installed, one for every Python test (CI's time), made
/// once under `target/test-venvs/metapolicy-env` and reused by later test binaries
/// (pip re-installs the package each time, so it is the tree's). `None`, with the
/// reason printed, when no `python3 -m venv` or no package index is reachable.
pub fn metapolicy_env_python() -> Option<PathBuf> {
    static VENV: std::sync::OnceLock<Option<PathBuf>> = std::sync::OnceLock::new();
    VENV.get_or_init(|| {
        let package = format!("{}[test]", workspace().join("python").display());
        // rliable for the report's aggregates (its arch needs a pandas before 3).
        test_venv(
            "metapolicy-env",
            &[&package, "rliable==1.2.0", "pandas>=2,<3"],
        )
    })
    .clone()
}

/// The python of a venv `target/test-venvs/<name>` with `requirements` installed
/// (made once, reused by later test binaries; pip brings it up to date each time).
/// `None`, with the reason printed, when no `python3 -m venv` or no package index
/// is reachable.
pub fn test_venv(name: &str, requirements: &[&str]) -> Option<PathBuf> {
    let target = binary("learner")
        .parent()
        .and_then(Path::parent)
        .expect("target directory")
        .join("test-venvs");
    let venv = target.join(name);
    let python = venv.join("bin/python");
    if !python.exists() {
        std::fs::create_dir_all(&target).ok()?;
        let made = Command::new("python3")
            .args(["-m", "venv", venv.to_str().unwrap()])
            .status()
            .is_ok_and(|s| s.success());
        if !made {
            eprintln!("SKIPPED: `python3 -m venv` failed");
            return None;
        }
    }
    let installed = Command::new(&python)
        .args(["-m", "pip", "install", "-q", "--disable-pip-version-check"])
        .args(requirements)
        .status()
        .is_ok_and(|s| s.success());
    if !installed {
        eprintln!("SKIPPED: pip could not install {requirements:?} (no package index?)");
        return None;
    }
    Some(python)
}
