//! `trocar-control`: see `trocar_control::cli`.

fn main() {
    trocar_control::cli::main();
}
