//! A `trocar-vision run` on the synthetic camera, as the process tests set it up.

use std::path::{Path, PathBuf};
use trocar_vision::board::BoardSpec;

/// Write into `dir` an 800 × 600 pinhole camera, an iceoryx2 transport with a service prefix
/// unique to this test process and `name`, and `vision.toml` for the synthetic source: `source`
/// adds keys to `[source]`, `extra` adds tables after the default board and a closed overlay.
/// Returns the config's path.
pub fn synthetic_run_config(dir: &Path, name: &str, source: &str, extra: &str) -> PathBuf {
    let intr = trocar_vision::intrinsics::Intrinsics::pinhole(800, 600, 800.0);
    std::fs::write(dir.join("cam.yaml"), intr.to_ros_yaml("cam")).unwrap();
    let prefix = format!("trocar-vision-test-{}-{name}", std::process::id());
    std::fs::write(
        dir.join("transport.toml"),
        format!("[iceoryx2]\nservice_prefix = \"{prefix}\"\n"),
    )
    .unwrap();
    let cfg = dir.join("vision.toml");
    std::fs::write(
        &cfg,
        format!(
            "intrinsics = \"cam.yaml\"\ntransport = \"transport.toml\"\n[source]\nkind = \"synthetic\"\n{source}\n\
             [board]\n{}\n[overlay]\nwindow = \"off\"\n{extra}",
            BoardSpec::default_grid().to_toml()
        ),
    )
    .unwrap();
    cfg
}
