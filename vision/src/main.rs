//! `trocar-vision`: see `trocar_vision::cli`.

fn main() {
    trocar_vision::cli::main();
}
