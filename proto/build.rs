//! Compiles `metapolicy.proto` with a vendored `protoc`, so a fresh machine with only
//! the Rust toolchain can build the workspace.

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // SAFETY: build scripts are single-threaded; nothing else reads the environment yet.
    unsafe { std::env::set_var("PROTOC", protoc_bin_vendored::protoc_bin_path()?) };
    println!("cargo:rerun-if-changed=metapolicy.proto");
    tonic_prost_build::configure().compile_protos(&["metapolicy.proto"], &["."])?;
    Ok(())
}
