//! Compiles `metapolicy.proto` (the rollout protocol) and `environment.proto` (the
//! environment protocol) with a vendored `protoc`, so a fresh machine with only
//! the Rust toolchain can build the workspace, and records the commit the binaries are
//! built from (`--version`).

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // SAFETY: build scripts are single-threaded; nothing else reads the environment yet.
    unsafe { std::env::set_var("PROTOC", protoc_bin_vendored::protoc_bin_path()?) };
    println!("cargo:rerun-if-changed=metapolicy.proto");
    println!("cargo:rerun-if-changed=environment.proto");
    // The descriptor set is what the learner's reflection service answers with.
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR")?);
    tonic_prost_build::configure()
        .file_descriptor_set_path(out.join("metapolicy_descriptor.bin"))
        // Shared by every session's message, not copied into each.
        .bytes(".metapolicy.v1.Weights.parameters")
        .compile_protos(&["metapolicy.proto"], &["."])?;
    // The environment protocol: only its client is Rust (servers are Python).
    tonic_prost_build::configure()
        .build_server(false)
        .compile_protos(&["environment.proto"], &["."])?;
    record_commit();
    Ok(())
}

/// `METAPOLICY_COMMIT`: the short commit hash, or `unknown` outside a git checkout (a
/// source tarball, an image built without `.git`). Uncommitted changes are not
/// marked: watching the index would rebuild every crate after each `git status`.
fn record_commit() {
    let git = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    let commit = git(&["rev-parse", "--short=12", "HEAD"]).unwrap_or_else(|| "unknown".into());
    println!("cargo:rustc-env=METAPOLICY_COMMIT={commit}");
    // A new commit or checkout changes what HEAD resolves to.
    // (Only files that exist: cargo reruns a script whose watched file is missing.)
    if let Some(dir) = git(&["rev-parse", "--absolute-git-dir"]) {
        let mut watched = vec![format!("{dir}/HEAD"), format!("{dir}/packed-refs")];
        if let Some(head) = git(&["symbolic-ref", "-q", "HEAD"]) {
            watched.push(format!("{dir}/{head}"));
        }
        for file in watched.iter().filter(|f| std::path::Path::new(f).exists()) {
            println!("cargo:rerun-if-changed={file}");
        }
    }
}
