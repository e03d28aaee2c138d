//! The `countertop` binary: the CLI with the built-in plugins.

// mimalloc rather than glibc's malloc: the stages allocate and free many image-sized buffers,
// and glibc hands them back to the kernel and faults them in again (a fresh shard process ran
// selective search 35% slower than the same code late in a long run; with mimalloc both run
// at the long run's speed). A binary of your own with your plugins picks its own allocator.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    countertop_cli::main_with(countertop_runner::builtin_registry())
}
