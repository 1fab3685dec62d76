//! A soak on loopback, bounded in time and count (issue 12, case 2): while
//! three workers with the token run a 30-iteration experiment, the test holds 1,100 idle
//! TCP connections against a learner limited to 1,024 open files (more than it could
//! hold before admission was capped: it then failed to write its checkpoint), churns
//! thousands of connections, and floods it with sessions that present a wrong token. The run
//! must finish with the local run's results, the learner's memory and log must stay
//! under their bounds, and the idle (and half-open) connections must be closed by
//! the learner while it runs.

use std::io::Read;
use std::time::{Duration, Instant};

use metapolicy_tests::{
    Reaped, append, car_sd_meta_config, final_parameters, free_port, progress_without_time, run_ok,
};

const TRAIN: &str = "iterations = 30\ncheckpoint_every = 5";
const SEED: u64 = 21;
const IDLE: usize = 1100;
/// Peak resident memory the learner may reach (it runs in ~50 MiB).
const RSS_BOUND_KIB: u64 = 256 * 1024;
/// Its log may not grow past this, whatever the flood.
const LOG_BOUND_BYTES: u64 = 1 << 20;

#[test]
fn idle_connections_churn_and_a_wrong_token_flood_do_not_harm_a_run() {
    if !std::path::Path::new("/usr/bin/prlimit").exists() {
        eprintln!("SKIPPED the soak: no prlimit to limit the learner's open files");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    // The local run every bit of the remote one must match.
    let local = dir.path().join("local");
    let cfg = car_sd_meta_config(
        dir.path(),
        "local",
        SEED,
        &format!("{TRAIN}\nlocal_workers = 2"),
        &local,
    );
    run_ok("learner", &["--config", cfg.to_str().unwrap()]);

    let remote = dir.path().join("remote");
    let cfg = car_sd_meta_config(
        dir.path(),
        "remote",
        SEED,
        &format!("{TRAIN}\nlocal_workers = 0"),
        &remote,
    );
    let port = free_port();
    append(
        &cfg,
        &format!(
            "[service]\nlisten = \"127.0.0.1:{port}\"\nmin_workers = 3\ntoken = \"s3cret\"\nheartbeat_seconds = 0.5"
        ),
    );
    let log = dir.path().join("learner.log");
    let mut learner = Reaped::spawn_wrapped(
        &["prlimit", "--nofile=1024:1024"],
        "learner",
        &["--config", cfg.to_str().unwrap()],
        &[],
        &log,
    );
    let address = format!("127.0.0.1:{port}");
    let deadline = Instant::now() + Duration::from_secs(60);
    while std::net::TcpStream::connect(&address).is_err() {
        assert!(
            Instant::now() < deadline && learner.running(),
            "{}",
            learner.log_text()
        );
        std::thread::sleep(Duration::from_millis(20));
    }

    // Connections that never send a byte, and some that send HTTP/2's preface and
    // then nothing (they would pass a first-byte deadline).
    let opened = Instant::now();
    let idle: Vec<std::net::TcpStream> = (0..IDLE)
        .filter_map(|i| {
            let mut c = std::net::TcpStream::connect(&address).ok()?;
            if i % 4 == 0 {
                use std::io::Write;
                let _ = c.write_all(b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n");
            }
            Some(c)
        })
        .collect();
    assert!(
        idle.len() >= IDLE / 2,
        "only {} idle connections",
        idle.len()
    );

    // Churn and a wrong-token flood, each bounded in count and time.
    let churn = {
        let address = address.clone();
        std::thread::spawn(move || {
            let until = Instant::now() + Duration::from_secs(15);
            let mut made = 0;
            while made < 3000 && Instant::now() < until {
                if std::net::TcpStream::connect(&address).is_ok() {
                    made += 1;
                }
            }
            made
        })
    };
    let flood = {
        let url = format!("http://{address}");
        std::thread::spawn(move || wrong_token_flood(url, 300, Duration::from_secs(25)))
    };

    // Two of the three honest workers the run waits for (min_workers = 3), so that
    // it cannot start, let alone finish, before the checks below, however fast the
    // machine: the learner must close the idle connections while it runs.
    let url = format!("http://{address}");
    let env = [("METAPOLICY_TOKEN", "s3cret")];
    let honest = |i: usize| {
        Reaped::spawn(
            "worker",
            &["--connect", &url, "--name", &format!("honest-{i}")],
            &env,
            &dir.path().join(format!("worker-{i}.log")),
        )
    };
    let mut workers: Vec<Reaped> = (0..2).map(honest).collect();

    // Just past the 10 s admission deadline: the idle and the half-open connections
    // alike are closed by the learner. Each check waits up to 3 s for the close.
    std::thread::sleep(Duration::from_millis(10_500).saturating_sub(opened.elapsed()));
    let mut idle = idle;
    for (i, c) in idle.iter_mut().enumerate().step_by(25) {
        assert!(
            closed_by_peer(c),
            "connection {i} is still open after 10.5 + 3 s"
        );
    }
    assert!(learner.running(), "{}", learner.log_text());
    assert!(
        !run_started(&remote),
        "the run started without its third worker"
    );
    workers.push(honest(2));

    let mut peak = 0;
    let deadline = Instant::now() + Duration::from_secs(180);
    while learner.running() {
        peak = peak.max(learner.peak_rss_kib().unwrap_or(0));
        assert!(
            Instant::now() < deadline,
            "the run did not finish:\n{}",
            learner.log_text()
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let status = learner.wait(Duration::from_secs(1));
    assert!(status.success(), "{}", learner.log_text());
    let churned = churn.join().unwrap();
    let refused = flood.join().unwrap();
    let log_bytes = std::fs::metadata(&log).unwrap().len();
    println!(
        "soak: {} idle connections held, {churned} churned, {refused} wrong-token sessions refused; learner peak RSS {} KiB, log {log_bytes} bytes",
        idle.len(),
        peak
    );
    assert_eq!(
        progress_without_time(&remote),
        progress_without_time(&local)
    );
    assert_eq!(final_parameters(&remote), final_parameters(&local));
    assert!(peak > 0 && peak < RSS_BOUND_KIB, "peak RSS {peak} KiB");
    assert!(log_bytes < LOG_BOUND_BYTES, "log of {log_bytes} bytes");
    assert!(refused > 0, "the wrong-token flood was never refused");
    // One log line per address per 10 s, however many wrong tokens.
    let wrong_lines = learner
        .log_text()
        .lines()
        .filter(|l| l.contains("without the right token"))
        .count();
    assert!(wrong_lines <= 4, "{wrong_lines} wrong-token log lines");
}

/// Whether the run in `dir` has written a progress row.
fn run_started(dir: &std::path::Path) -> bool {
    std::fs::read_to_string(dir.join("progress.csv")).is_ok_and(|t| t.lines().count() > 1)
}

/// Whether the learner closed `c`: past its greeting, reading ends (end-of-file or
/// a reset) instead of waiting.
fn closed_by_peer(c: &mut std::net::TcpStream) -> bool {
    c.set_read_timeout(Some(Duration::from_secs(3))).unwrap();
    let mut buf = [0u8; 4096];
    loop {
        match c.read(&mut buf) {
            Ok(0) => return true,
            Ok(_) => continue,
            Err(e) => {
                return !matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                );
            }
        }
    }
}

/// Opens sessions with a wrong token until the learner has refused `count` of them,
/// for at most `limit` and 5,000 attempts (while idle connections fill the
/// admission limit, attempts are closed before they reach the service); returns how
/// many the learner refused (as unauthenticated, or throttled).
fn wrong_token_flood(url: String, count: usize, limit: Duration) -> usize {
    use metapolicy_proto::rollout_client::RolloutClient;
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    runtime.block_on(async move {
        let until = Instant::now() + limit;
        let mut refused = 0;
        for _ in 0..5000 {
            if refused >= count || Instant::now() > until {
                break;
            }
            let Ok(mut client) = RolloutClient::connect(url.clone()).await else {
                tokio::time::sleep(Duration::from_millis(20)).await;
                continue;
            };
            let mut request = tonic::Request::new(tokio_stream::empty());
            request
                .metadata_mut()
                .insert("authorization", "Bearer wrong".parse().unwrap());
            match client.session(request).await {
                Err(status)
                    if matches!(
                        status.code(),
                        tonic::Code::Unauthenticated | tonic::Code::ResourceExhausted
                    ) =>
                {
                    refused += 1
                }
                _ => tokio::time::sleep(Duration::from_millis(20)).await,
            }
        }
        refused
    })
}

/// Unauthenticated connections cannot lock anyone out (issue 19, case 2): 20
/// loopback addresses hold 16 idle connections each (320, past the 288 slots of
/// `max_workers` 256 + 32), reopening every one the learner closes, while a health
/// probe must answer and a new worker with the token must join, each within 10 s.
/// (Before, the probe said "has no health service" and the worker got in ~41 s
/// after the flood stopped.)
#[test]
fn an_idle_connection_flood_neither_locks_out_a_worker_nor_the_health_probe() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("flooded");
    let cfg = car_sd_meta_config(
        dir.path(),
        "flooded",
        SEED,
        "iterations = 3\nlocal_workers = 0",
        &run_dir,
    );
    let port = free_port();
    append(
        &cfg,
        &format!("[service]\nlisten = \"127.0.0.1:{port}\"\ntoken = \"s3cret\""),
    );
    let mut learner = Reaped::spawn(
        "learner",
        &["--config", cfg.to_str().unwrap()],
        &[],
        &dir.path().join("learner.log"),
    );
    let address: std::net::SocketAddr = format!("127.0.0.1:{port}").parse().unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    while std::net::TcpStream::connect(address).is_err() {
        assert!(
            Instant::now() < deadline && learner.running(),
            "{}",
            learner.log_text()
        );
        std::thread::sleep(Duration::from_millis(20));
    }

    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let flood = {
        let stop = stop.clone();
        std::thread::spawn(move || hold_idle_connections(address, 20, 16, &stop))
    };
    // The flood is in place: every slot is taken.
    std::thread::sleep(Duration::from_secs(2));

    let url = format!("http://{address}");
    let asked = Instant::now();
    let mut probe = Reaped::spawn(
        "worker",
        &["health", "--connect", &url],
        &[],
        &dir.path().join("health.log"),
    );
    let status = probe.wait(Duration::from_secs(10));
    let health_took = asked.elapsed();
    assert!(
        status.success(),
        "the health probe failed:\n{}",
        probe.log_text()
    );

    let joined = Instant::now();
    let _worker = Reaped::spawn(
        "worker",
        &["--connect", &url, "--once"],
        &[("METAPOLICY_TOKEN", "s3cret")],
        &dir.path().join("worker.log"),
    );
    while !run_started(&run_dir) {
        assert!(
            joined.elapsed() < Duration::from_secs(10),
            "the worker did not get in within 10 s:\n{}",
            learner.log_text()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let join_took = joined.elapsed();
    let status = learner.wait(Duration::from_secs(60));
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
    let (held, reopened) = flood.join().unwrap();
    println!(
        "flood: {held} idle connections held, {reopened} reopened; health answered in \
         {health_took:?}, the worker's first iteration {join_took:?} after it started"
    );
    assert!(status.success(), "{}", learner.log_text());
    assert!(
        reopened > 0,
        "the learner closed none of the idle connections"
    );
}

/// Holds `per_address` idle connections from each of `addresses` loopback source
/// addresses (127.0.0.2, ...) to `target`, reopening each one that is closed, until
/// `stop` (at most 60 s and 100,000 connections); returns how many were held at
/// first and how many were reopened.
fn hold_idle_connections(
    target: std::net::SocketAddr,
    addresses: u8,
    per_address: usize,
    stop: &std::sync::atomic::AtomicBool,
) -> (usize, usize) {
    let open = |source: u8| -> Option<std::net::TcpStream> {
        let socket =
            socket2::Socket::new(socket2::Domain::IPV4, socket2::Type::STREAM, None).ok()?;
        let from = std::net::SocketAddr::from(([127, 0, 0, source], 0));
        socket.bind(&from.into()).ok()?;
        socket.connect(&target.into()).ok()?;
        let stream: std::net::TcpStream = socket.into();
        stream.set_nonblocking(true).ok()?;
        Some(stream)
    };
    let mut held: Vec<(u8, Option<std::net::TcpStream>)> = (0..addresses)
        .flat_map(|a| (0..per_address).map(move |_| 2 + a))
        .map(|source| (source, open(source)))
        .collect();
    let first = held.iter().filter(|(_, c)| c.is_some()).count();
    let (until, mut reopened, mut made) = (Instant::now() + Duration::from_secs(60), 0, first);
    let mut buf = [0u8; 4096];
    while !stop.load(std::sync::atomic::Ordering::SeqCst)
        && Instant::now() < until
        && made < 100_000
    {
        for (source, connection) in &mut held {
            let closed = match connection {
                None => true,
                Some(c) => match c.read(&mut buf) {
                    Ok(0) => true,
                    Ok(_) => false,
                    Err(e) => e.kind() != std::io::ErrorKind::WouldBlock,
                },
            };
            if closed {
                *connection = open(*source);
                made += 1;
                reopened += 1;
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    (first, reopened)
}
