//! `trainer` with the DC motor beside the built-in plants: `--env dc-motor`.

fn main() -> std::process::ExitCode {
    if let Err(e) = trainer::environment::register::<dc_motor::DcMotor>() {
        eprintln!("dc-motor-trainer: {e}");
        return std::process::ExitCode::from(artifacts::exit::BAD_INPUT);
    }
    trainer::cli::main()
}
