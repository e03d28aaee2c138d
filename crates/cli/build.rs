//! Records the Cargo profile and optimisation level, which the benches print with their tables.
fn main() {
    for (var, name) in [("PROFILE", "COUNTERTOP_BUILD_PROFILE"), ("OPT_LEVEL", "COUNTERTOP_OPT_LEVEL")] {
        println!("cargo:rustc-env={name}={}", std::env::var(var).unwrap_or_else(|_| "?".into()));
    }
    println!("cargo:rerun-if-changed=build.rs");
}
