//! The `firmware-sim` command ([`firmware_sim::cli`]) for every `envs` plant.

fn main() -> std::process::ExitCode {
    firmware_sim::cli::main::<envs::AnyEnv>()
}
