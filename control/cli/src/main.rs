//! `trocar-control`: see the `trocar_control` library.

fn main() {
    trocar_control::main();
}
