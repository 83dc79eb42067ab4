//! `firmware-sim` for the DC motor: its scenario files (`plant = "dc-motor"`) and policies.

fn main() -> std::process::ExitCode {
    firmware_sim::cli::main::<envs::Episode<dc_motor::DcMotor>>()
}
