//! `trocar-control`, built inside the pipeline-tests package (see Cargo.toml).
fn main() {
    trocar_control::main();
}
