//! The `countertop` binary: the CLI with the built-in plugins.

fn main() -> std::process::ExitCode {
    countertop_cli::main_with(countertop_runner::builtin_registry())
}
