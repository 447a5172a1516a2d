//! `trocar-vision`, built inside the pipeline-tests package (see Cargo.toml).
fn main() {
    trocar_vision::cli::main();
}
