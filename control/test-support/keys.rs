//! Key files and a keyed UDP transport on free loopback ports for the process tests. Included
//! with `#[path = "../../test-support/keys.rs"] mod keys;`.

use std::path::Path;

/// A 32-byte key file of `byte` (two hex digits) readable by its owner only (the transport
/// refuses others).
pub fn write_key(path: &Path, byte: &str) {
    std::fs::write(path, byte.repeat(32)).unwrap();
    std::fs::set_permissions(path, std::os::unix::fs::PermissionsExt::from_mode(0o600)).unwrap();
}

/// A UDP transport config on free loopback ports with `command_key` as the command family's
/// key (commands and replies need their own key, docs/transport.md), and nothing else keyed.
pub fn udp_transport(command_key: &Path) -> String {
    let ports = trocar_shared::loopback_ports::free_udp_ports(6).unwrap();
    let port = |i: usize| ports[i];
    format!(
        "transport = \"udp\"\n[udp.keys]\ncommand = \"{}\"\n[udp.ports]\ntrocar_estimate = {}\ntask_path = {}\n\
         control_telemetry = {}\nmaster_state = {}\ncommand = {}\nreply = {}\n",
        command_key.display(),
        port(0),
        port(1),
        port(2),
        port(3),
        port(4),
        port(5)
    )
}

/// A UDP transport with every family keyed (`vision.key`, `command.key`, `master.key` written
/// into `dir`), as on two PCs.
pub fn keyed_udp_transport(dir: &Path) -> String {
    write_key(&dir.join("vision.key"), "3c");
    write_key(&dir.join("command.key"), "5a");
    write_key(&dir.join("master.key"), "77");
    format!(
        "{}[udp]\nkey_file = \"{}\"\n",
        udp_transport(&dir.join("command.key")).replace(
            "[udp.keys]\n",
            &format!("[udp.keys]\nmaster = \"{}\"\n", dir.join("master.key").display())
        ),
        dir.join("vision.key").display()
    )
}
