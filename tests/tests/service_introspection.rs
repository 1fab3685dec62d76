//! What operators' tools see of a learner (issue 15): its Prometheus `/metrics`
//! (`service.metrics_listen`) scraped while it waits for workers and mid-run, and
//! gRPC reflection (what grpcurl uses) listing and describing its services.

use std::time::{Duration, Instant};

use metapolicy_tests::{Reaped, append, car_sd_meta_config, free_port, http, metric_sample};
use prost::Message;
use tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient;
use tonic_reflection::pb::v1::server_reflection_request::MessageRequest;
use tonic_reflection::pb::v1::server_reflection_response::MessageResponse;
use tonic_reflection::pb::v1::{ServerReflectionRequest, ServerReflectionResponse};

const ITERATIONS: u64 = 150;
const LIMIT: Duration = Duration::from_secs(180);

/// The value of `name`'s one sample in a scrape.
fn sample(scrape: &str, name: &str) -> f64 {
    metric_sample(scrape, name).unwrap_or_else(|| panic!("no {name} in\n{scrape}"))
}

fn reflect(url: &str, requests: Vec<MessageRequest>) -> Vec<MessageResponse> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    runtime.block_on(async {
        let channel = tonic::transport::Endpoint::from_shared(url.to_string())
            .unwrap()
            .connect()
            .await
            .expect("connecting for reflection");
        let mut client = ServerReflectionClient::new(channel);
        let requests: Vec<ServerReflectionRequest> = requests
            .into_iter()
            .map(|r| ServerReflectionRequest {
                host: String::new(),
                message_request: Some(r),
            })
            .collect();
        let mut answers = client
            .server_reflection_info(tokio_stream::iter(requests))
            .await
            .expect("reflection")
            .into_inner();
        let mut out = Vec::new();
        while let Some(ServerReflectionResponse {
            message_response, ..
        }) = answers.message().await.expect("a reflection answer")
        {
            out.extend(message_response);
        }
        out
    })
}

#[test]
fn metrics_are_scraped_mid_run_and_reflection_describes_the_services() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let cfg = car_sd_meta_config(
        dir.path(),
        "observed",
        5,
        &format!("iterations = {ITERATIONS}\nlocal_workers = 0"),
        &run_dir,
    );
    let port = free_port();
    // Two free ports a moment apart may be one.
    let metrics_port = std::iter::repeat_with(free_port)
        .find(|&p| p != port)
        .unwrap();
    append(
        &cfg,
        &format!(
            "[service]\nlisten = \"127.0.0.1:{port}\"\nmin_workers = 1\nmetrics_listen = \"127.0.0.1:{metrics_port}\""
        ),
    );
    let mut learner = Reaped::spawn(
        "learner",
        &["--config", cfg.to_str().unwrap()],
        &[],
        &dir.path().join("learner.log"),
    );
    let metrics = format!("127.0.0.1:{metrics_port}");
    let url = format!("http://127.0.0.1:{port}");

    // Waiting for its worker: iteration 0, no worker, the planned iterations.
    let deadline = Instant::now() + LIMIT;
    let waiting = loop {
        if let Some((200, body)) = http(&metrics, "GET", "/metrics") {
            break body;
        }
        assert!(learner.running(), "{}", learner.log_text());
        assert!(Instant::now() < deadline, "no /metrics");
        std::thread::sleep(Duration::from_millis(50));
    };
    assert_eq!(sample(&waiting, "metapolicy_iteration"), 0.0);
    assert_eq!(sample(&waiting, "metapolicy_workers_connected"), 0.0);
    assert_eq!(
        sample(&waiting, "metapolicy_iterations_planned"),
        ITERATIONS as f64
    );
    assert!(waiting.contains("# TYPE metapolicy_env_steps_total counter"));
    assert!(
        waiting.contains(r#"experiment="observed",seed="5""#),
        "{waiting}"
    );
    assert_eq!(http(&metrics, "GET", "/").map(|r| r.0), Some(404));
    assert_eq!(http(&metrics, "POST", "/metrics").map(|r| r.0), Some(405));

    // Reflection: the services, and the file that declares the rollout service.
    let answers = reflect(
        &url,
        vec![
            MessageRequest::ListServices(String::new()),
            MessageRequest::FileContainingSymbol("metapolicy.v1.Rollout".into()),
        ],
    );
    let Some(MessageResponse::ListServicesResponse(list)) = answers.first() else {
        panic!("no service list: {answers:?}");
    };
    let names: Vec<&str> = list.service.iter().map(|s| s.name.as_str()).collect();
    for name in [
        "metapolicy.v1.Rollout",
        "grpc.health.v1.Health",
        "grpc.reflection.v1.ServerReflection",
    ] {
        assert!(names.contains(&name), "{names:?}");
    }
    let Some(MessageResponse::FileDescriptorResponse(files)) = answers.get(1) else {
        panic!("no file descriptor: {answers:?}");
    };
    let file = prost_types::FileDescriptorProto::decode(&files.file_descriptor_proto[0][..])
        .expect("a FileDescriptorProto");
    assert_eq!(file.package(), "metapolicy.v1");
    let rollout = file.service.iter().find(|s| s.name() == "Rollout").unwrap();
    assert!(rollout.method.iter().any(|m| m.name() == "Session"));

    // Mid-run: an iteration between the first and the last, with its worker.
    let _worker = Reaped::spawn(
        "worker",
        &["--connect", &url, "--name", "w0"],
        &[],
        &dir.path().join("worker.log"),
    );
    let mut mid_run = None;
    while learner.running() {
        assert!(Instant::now() < deadline, "{}", learner.log_text());
        if let Some((200, body)) = http(&metrics, "GET", "/metrics") {
            let it = sample(&body, "metapolicy_iteration");
            if it > 0.0 && it < ITERATIONS as f64 && mid_run.is_none() {
                mid_run = Some(body);
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(learner.wait(Duration::from_secs(1)).success());
    let mid_run = mid_run.expect("never scraped the run mid-way");
    let it = sample(&mid_run, "metapolicy_iteration");
    assert_eq!(sample(&mid_run, "metapolicy_workers_connected"), 1.0);
    // Each iteration samples at least batch_size (1,000) steps.
    assert!(sample(&mid_run, "metapolicy_env_steps_total") >= 1000.0 * it);
    assert!(sample(&mid_run, "metapolicy_samples_per_second") > 0.0);
    assert!(sample(&mid_run, "metapolicy_trpo_update_seconds_total") > 0.0);
    // The iteration it showed is one the run wrote.
    let rows = std::fs::read_to_string(run_dir.join("progress.csv")).unwrap();
    assert_eq!(rows.lines().count() as u64, ITERATIONS + 1);
    // The endpoint ends with the run.
    assert!(http(&metrics, "GET", "/metrics").is_none());
}
