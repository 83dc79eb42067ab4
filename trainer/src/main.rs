//! The `trainer` command ([`trainer::cli`]).

fn main() -> std::process::ExitCode {
    trainer::cli::main()
}
