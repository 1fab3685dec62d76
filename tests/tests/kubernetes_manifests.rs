//! deploy/kubernetes rendered with `kubectl kustomize` (the base, the TLS overlay
//! and the report's Jobs) and validated offline against the Kubernetes 1.30 schemas
//! (`kubernetes-validate`, strict: no unknown fields), plus what the schemas cannot
//! say: the objects a user counts on are there, the shard count agrees across the
//! Jobs, every container runs the same image, the learner's token comes from the
//! Secret. Nothing is applied to a cluster (there is none here).
//!
//! Skipped, with a message saying so, when there is no kubectl or no package index.

use std::process::Command;

use metapolicy_tests::{test_venv, workspace};

/// Checks the rendered manifests (one YAML stream per file) with the schemas and
/// the rules above; prints what it checked, exits non-zero naming what failed.
const CHECK: &str = r#"
import sys, yaml, kubernetes_validate
from kubernetes_validate.utils import ValidationError, SchemaNotFoundError

failures = []
def fail(why):
    failures.append(why)

rendered = {}
for path in sys.argv[1:]:
    docs = [d for d in yaml.safe_load_all(open(path)) if d]
    rendered[path] = docs
    for d in docs:
        what = f"{path}: {d.get('kind')} {d.get('metadata', {}).get('name')}"
        try:
            kubernetes_validate.validate(d, "1.30.0", strict=True)
        except ValidationError as e:
            fail(f"{what}: {e.message} at {'/'.join(map(str, e.path))}")
        except SchemaNotFoundError as e:
            fail(f"{what}: no schema ({e})")
    print(f"{path}: {len(docs)} objects valid against 1.30.0" if not failures else f"{path}: checked")

def objects(path, kind):
    return {d["metadata"]["name"]: d for d in rendered[path] if d["kind"] == kind}

def containers(obj):
    spec = obj["spec"]["template"]["spec"]
    return spec.get("initContainers", []) + spec["containers"]

base, tls, report = sys.argv[1:4]
for path in (base, tls):
    jobs, deployments = objects(path, "Job"), objects(path, "Deployment")
    services, secrets = objects(path, "Service"), objects(path, "Secret")
    claims = objects(path, "PersistentVolumeClaim")
    if "learner" not in jobs: fail(f"{path}: no learner Job")
    if "worker" not in deployments: fail(f"{path}: no worker Deployment")
    if "learner" not in services: fail(f"{path}: no learner Service")
    token = [n for n in secrets if n.startswith("metapolicy-token")]
    if not token: fail(f"{path}: no token Secret")
    if "metapolicy-runs" not in claims: fail(f"{path}: no runs PersistentVolumeClaim")
    learner = jobs.get("learner")
    if learner:
        spec = learner["spec"]["template"]["spec"]
        volumes = {v["name"]: v for v in spec["volumes"]}
        if volumes.get("runs", {}).get("persistentVolumeClaim", {}).get("claimName") != "metapolicy-runs":
            fail(f"{path}: the learner's runs are not on its claim")
        if volumes.get("token", {}).get("secret", {}).get("secretName") not in token:
            fail(f"{path}: the learner's token is not the Secret")
        c = spec["containers"][0]
        if "--resume-if-present" not in c["args"]: fail(f"{path}: a rescheduled learner would not resume")
        for probe in ("startupProbe", "livenessProbe", "readinessProbe"):
            if probe not in c: fail(f"{path}: the learner has no {probe}")
        if "requests" not in c.get("resources", {}): fail(f"{path}: the learner requests nothing")
    worker = deployments.get("worker")
    if worker and "requests" not in worker["spec"]["template"]["spec"]["containers"][0].get("resources", {}):
        fail(f"{path}: a worker requests nothing")
args = " ".join(objects(tls, "Deployment")["worker"]["spec"]["template"]["spec"]["containers"][0]["args"])
if "https://learner:50051" not in args or "--ca-cert" not in args:
    fail(f"{tls}: the workers do not connect over TLS: {args}")
config = next(iter(objects(tls, "ConfigMap").values()))["data"]["experiment.toml"]
if "[service.tls]" not in config: fail(f"{tls}: the learner's experiment has no [service.tls]")

jobs = objects(report, "Job")
shards, merge = jobs.get("report-shards"), jobs.get("report-merge")
if not shards or not merge:
    fail(f"{report}: the shards and merge Jobs are not both there")
else:
    if shards["spec"].get("completionMode") != "Indexed": fail(f"{report}: the shards Job is not Indexed")
    n = shards["spec"]["completions"]
    if shards["spec"].get("parallelism") != n: fail(f"{report}: parallelism != completions")
    counted = [(shards, "shard"), (merge, "wait-for-shards")]
    for job, name in counted:
        c = next((c for c in containers(job) if c["name"] == name), None)
        env = {e["name"]: e.get("value") for e in (c or {}).get("env", [])}
        if env.get("SHARDS") != str(n):
            fail(f"{report}: {job['metadata']['name']}/{name} has SHARDS={env.get('SHARDS')}, the Job makes {n}")
    if objects(report, "PersistentVolumeClaim")["metapolicy-reports"]["spec"]["accessModes"] != ["ReadWriteMany"]:
        fail(f"{report}: shards on several nodes need a ReadWriteMany claim")

images = set()
for path, docs in rendered.items():
    for d in docs:
        if d["kind"] in ("Job", "Deployment"):
            images |= {c["image"] for c in containers(d)}
if images != {"metapolicy:local"}:
    fail(f"the containers run {sorted(images)}, not one image")

for f in failures:
    print("FAILED:", f)
sys.exit(1 if failures else 0)
"#;

#[test]
fn the_kubernetes_manifests_render_and_validate_offline() {
    if !Command::new("kubectl")
        .args(["version", "--client"])
        .output()
        .is_ok_and(|o| o.status.success())
    {
        eprintln!(
            "SKIPPED the_kubernetes_manifests_render_and_validate_offline: no kubectl here (Debian's package `kubectl`)"
        );
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    // A copy of the manifests: the token a user makes first goes in it.
    let tree = dir.path().join("kubernetes");
    let copied = Command::new("cp")
        .arg("-r")
        .arg(workspace().join("deploy/kubernetes"))
        .arg(&tree)
        .status()
        .unwrap();
    assert!(copied.success());
    let _ = std::fs::remove_file(tree.join("base/token"));
    let render = |path: &str| {
        Command::new("kubectl")
            .arg("kustomize")
            .arg(tree.join(path))
            .output()
            .unwrap()
    };
    // No token, no manifests: nothing ships a default one.
    let without = render(".");
    assert!(
        !without.status.success() && String::from_utf8_lossy(&without.stderr).contains("token"),
        "rendered without a token: {}",
        String::from_utf8_lossy(&without.stderr)
    );
    std::fs::write(tree.join("base/token"), "a-test-token").unwrap();
    let mut files = Vec::new();
    for (name, path) in [("base", "."), ("tls", "overlays/tls"), ("report", "report")] {
        let out = render(path);
        assert!(
            out.status.success(),
            "kubectl kustomize {path}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let file = dir.path().join(format!("{name}.yaml"));
        std::fs::write(&file, &out.stdout).unwrap();
        files.push(file);
    }
    let Some(python) = test_venv("kubernetes-validate", &["kubernetes-validate==1.37.0"]) else {
        eprintln!(
            "SKIPPED the_kubernetes_manifests_render_and_validate_offline: no venv with kubernetes-validate"
        );
        return;
    };
    let out = Command::new(python)
        .arg("-c")
        .arg(CHECK)
        .args(&files)
        .output()
        .unwrap();
    let said =
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{said}");
    assert!(said.matches("valid against 1.30.0").count() == 3, "{said}");
}
