//! `trocar-calib`: intrinsics, hand-eye, pivot and trocar calibration (see `--help`).

fn main() -> std::process::ExitCode {
    trocar_calib::cli::main()
}
