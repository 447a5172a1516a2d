//! Config loading: defaults, and every rule rejected with a message naming the field.

use std::os::unix::fs::PermissionsExt;
use std::path::PathBuf;

use trocar_shared::config::load_key;
use trocar_shared::{Config, MessageKind, TransportKind};

/// A key file `name` with `bytes` and `mode` in a per-test directory.
fn key_file(test: &str, name: &str, bytes: &[u8], mode: u32) -> PathBuf {
    // Under target/ (cargo's per-package scratch for integration tests), not /tmp: the keys
    // and configs a test writes go with `cargo clean` instead of piling up in /tmp.
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("trocar-shared-{}-{test}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(mode)).unwrap();
    p
}

fn hex_key(byte: u8) -> Vec<u8> {
    format!("{byte:02x}").repeat(32).into_bytes()
}

/// Why a command subscriber cannot be created from `config` (which loads).
fn command_subscriber_refusal(config: &Config) -> String {
    let transport = trocar_shared::Transport::new(config).unwrap();
    transport
        .subscriber::<trocar_shared::Command>()
        .err()
        .expect("refused")
        .to_string()
}

fn err(toml: &str) -> String {
    Config::from_toml(toml)
        .expect_err("config must be rejected")
        .to_string()
}

#[test]
fn empty_config_is_local_iceoryx2_on_loopback_with_defaults() {
    let c = Config::from_toml("").unwrap();
    assert_eq!(c.transport, TransportKind::Iceoryx2);
    assert_eq!(c.iceoryx2.service_prefix, "trocar");
    assert_eq!(c.udp_peer(MessageKind::TrocarEstimate).to_string(), "127.0.0.1:47101");
    assert_eq!(c.udp_bind(MessageKind::Reply).to_string(), "127.0.0.1:47106");
    assert_eq!(c.age_limit(MessageKind::MasterState).limit_ns(), 30_000_000);
    assert_eq!(Config::from_toml(&c.to_toml()).unwrap(), c, "snapshot round-trips");
}

#[test]
fn each_invalid_value_names_its_field_and_rule() {
    let cases = [
        ("[udp.ports]\ntask_path = 0\n", "udp.ports.task_path: must be 1..=65535"),
        ("[udp.ports]\ntask_path = 70000\n", "udp.ports.task_path"),
        (
            "[udp.ports]\ncommand = 47101\n",
            "udp.ports.command: must differ from udp.ports.trocar_estimate",
        ),
        (
            "[udp]\npeer_address = \"localhost:1\"\n",
            "udp.peer_address: \"localhost:1\" is not an IPv4 or IPv6 address",
        ),
        ("[udp]\nbind_address = \"300.0.0.1\"\n", "udp.bind_address"),
        (
            "[age_limits_ms]\ntrocar_estimate = 0\n",
            "age_limits_ms.trocar_estimate: must be 1..=60000",
        ),
        (
            "[iceoryx2]\nservice_prefix = \"\"\n",
            "iceoryx2.service_prefix: must be 1..=64",
        ),
        ("[iceoryx2]\nservice_prefix = \"a b\"\n", "iceoryx2.service_prefix"),
        (
            "[bridge]\nto_udp = [\"trocar_estmate\"]\n",
            "bridge.to_udp: unknown message \"trocar_estmate\"",
        ),
        (
            "[bridge]\nto_udp = [\"reply\"]\nfrom_udp = [\"reply\"]\n",
            "bridge.from_udp: \"reply\" is also in bridge.to_udp",
        ),
        ("transport = \"tcp\"\n", "transport: unknown variant `tcp`"),
        ("[udp]\nprot = 1\n", "udp.prot: unknown field `prot`"),
        (
            "[udp.ports]\ntrocar_estimate = \"x\"\n",
            "udp.ports.trocar_estimate: invalid type",
        ),
        (
            "[udp]\nkey_file = \"/nonexistent/trocar.key\"\n",
            "udp.key_file: /nonexistent/trocar.key:",
        ),
        (
            "[udp.keys]\ncommand = \"/nonexistent/command.key\"\n",
            "udp.keys.command: /nonexistent/command.key:",
        ),
        (
            "[udp.keys]\nteleop = \"/k\"\n",
            "udp.keys.teleop: unknown field `teleop`",
        ),
        (
            "[udp]\nmax_clock_offset_ms = 0\n",
            "udp.max_clock_offset_ms: must be 1..=60000",
        ),
        (
            "[udp]\nmax_clock_offset_ms = 60001\n",
            "udp.max_clock_offset_ms: must be 1..=60000",
        ),
        (
            "[udp]\nmax_clock_offset_ms = 1e30\n",
            "udp.max_clock_offset_ms: invalid type",
        ),
        (
            "[udp]\nmax_clock_offset_ms = -1\n",
            "udp.max_clock_offset_ms: invalid value",
        ),
        (
            "[age_limits_ms]\ncommand = 1e30\n",
            "age_limits_ms.command: invalid type",
        ),
        (
            "[age_limits_ms]\ncommand = 18446744073709551615\n",
            "age_limits_ms.command",
        ),
        ("[udp.ports]\ncommand = -5\n", "udp.ports.command"),
        (
            "transport = \"udp\"\n[udp]\nbind_address = \"0.0.0.0\"\n",
            "udp.bind_address: 0.0.0.0 is not loopback and no key is configured (udp.keys, udp.key_file): \
             keyless UDP is refused off loopback",
        ),
        (
            "[udp]\nbind_address = \"192.168.10.1\"\n[bridge]\nfrom_udp = [\"trocar_estimate\"]\n",
            "udp.bind_address: 192.168.10.1 is not loopback and no key is configured",
        ),
    ];
    for (toml, expected) in cases {
        let got = err(toml);
        assert!(
            got.starts_with(expected),
            "config {toml:?}\n  got:  {got}\n  want: {expected}…"
        );
    }
}

#[test]
fn key_file_accepts_hex_or_raw_of_at_least_32_bytes() {
    let write = |name: &str, bytes: &[u8]| key_file("keys", name, bytes, 0o600);
    let hex = write("hex", format!("{}\n", "ab".repeat(32)).as_bytes());
    assert_eq!(load_key(&hex).unwrap(), vec![0xab; 32]);
    let raw = write("raw", &[0xfe; 40]);
    assert_eq!(load_key(&raw).unwrap(), vec![0xfe; 40]);
    let short_hex = write("short_hex", "ab".repeat(31).as_bytes());
    let e = load_key(&short_hex).unwrap_err().to_string();
    assert!(
        e.starts_with("udp.key_file:") && e.contains("31 bytes (hex), must be at least 32"),
        "{e}"
    );
    let short_raw = write("short_raw", &[0xfe; 16]);
    let e = load_key(&short_raw).unwrap_err().to_string();
    assert!(e.contains("16 bytes (raw), must be at least 32"), "{e}");
    let odd = write("odd", "abc".as_bytes());
    assert!(load_key(&odd).unwrap_err().to_string().contains("odd number"));
    let toml = format!("[udp]\nkey_file = \"{}\"\n", short_raw.display());
    assert!(err(&toml).starts_with("udp.key_file:"));
}

#[test]
fn a_key_file_readable_by_group_or_others_is_refused_naming_the_file_and_rule() {
    for mode in [0o640, 0o604, 0o660, 0o610, 0o644] {
        let path = key_file("modes", &format!("k{mode:o}"), &hex_key(0x11), mode);
        for field in ["key_file", "keys.vision", "keys.command"] {
            let (section, key) =
                field.rsplit_once('.').map_or(
                    ("udp", field),
                    |(s, k)| {
                        if s == "keys" {
                            ("udp.keys", k)
                        } else {
                            (s, k)
                        }
                    },
                );
            let toml = format!("[{section}]\n{key} = \"{}\"\n", path.display());
            let got = err(&toml);
            let want = format!(
                "udp.{field}: {}: mode {:04o} gives group/others access to the key; a key file must be \
                 readable by its owner only (mode & 0o077 == 0): chmod 600 {}",
                path.display(),
                mode,
                path.display()
            );
            assert_eq!(got, want, "mode {mode:o} as udp.{field}");
        }
    }
    let owner_only = key_file("modes", "k400", &hex_key(0x11), 0o400);
    assert_eq!(load_key(&owner_only).unwrap(), vec![0x11; 32], "0400 is fine");
}

#[test]
fn the_shared_key_file_never_signs_commands_or_master_state() {
    let shared = key_file("shortcut", "shared.key", &hex_key(0x22), 0o600);
    let c = Config::from_toml(&format!(
        "transport = \"udp\"\n[udp]\nkey_file = \"{}\"\n",
        shared.display()
    ))
    .unwrap();
    assert_eq!(c.udp_key(MessageKind::TrocarEstimate).unwrap(), Some(vec![0x22; 32]));
    assert_eq!(c.udp_key(MessageKind::ControlTelemetry).unwrap(), Some(vec![0x22; 32]));
    for (kind, field) in [
        (MessageKind::Command, "udp.keys.command"),
        (MessageKind::Reply, "udp.keys.command"),
        (MessageKind::MasterState, "udp.keys.master"),
    ] {
        let e = c.udp_key(kind).unwrap_err();
        assert_eq!(e.field, field);
        assert!(e.rule.contains("udp.key_file is set but is never used"), "{e}");
    }
    // The subscriber is refused too (not silently unauthenticated), naming the field.
    let e = command_subscriber_refusal(&c);
    assert!(e.starts_with("udp.keys.command: required for command frames"), "{e}");
    // A bridge that would forward commands with only the shared key does not load.
    let toml = format!(
        "[udp]\nkey_file = \"{}\"\n[bridge]\nfrom_udp = [\"command\"]\n",
        shared.display()
    );
    assert!(err(&toml).starts_with("udp.keys.command: required for command frames"));
    // With its own key, the command family uses it.
    let cmd = key_file("shortcut", "command.key", &hex_key(0x33), 0o600);
    let toml = format!(
        "[udp]\nkey_file = \"{}\"\n[udp.keys]\ncommand = \"{}\"\n",
        shared.display(),
        cmd.display()
    );
    let c = Config::from_toml(&toml).unwrap();
    assert_eq!(c.udp_key(MessageKind::Command).unwrap(), Some(vec![0x33; 32]));
    assert_eq!(c.udp_key(MessageKind::Reply).unwrap(), Some(vec![0x33; 32]));
}

#[test]
fn two_families_with_the_same_key_are_refused() {
    let a = key_file("samekey", "a.key", &hex_key(0x44), 0o600);
    let b = key_file("samekey", "b.key", &hex_key(0x44), 0o600);
    let toml = format!(
        "[udp.keys]\nvision = \"{}\"\ncommand = \"{}\"\n",
        a.display(),
        b.display()
    );
    // Families are checked in the order command, master, vision, telemetry.
    let got = err(&toml);
    assert!(
        got.starts_with(&format!(
            "udp.keys.vision: {}: same key as udp.keys.command",
            a.display()
        )),
        "{got}"
    );
}

#[test]
fn a_keyless_port_off_loopback_is_refused_naming_the_field() {
    // Keyed for vision only; binding the command port on a LAN address without a command key.
    let vision = key_file("offloop", "vision.key", &hex_key(0x55), 0o600);
    let toml = format!(
        "transport = \"udp\"\n[udp]\nbind_address = \"0.0.0.0\"\npeer_address = \"192.168.10.2\"\n\
         [udp.keys]\nvision = \"{}\"\n",
        vision.display()
    );
    let c = Config::from_toml(&toml).unwrap();
    let e = command_subscriber_refusal(&c);
    let transport = trocar_shared::Transport::new(&c).unwrap();
    assert_eq!(
        e,
        "udp.bind_address: 0.0.0.0 is not loopback and this port has no key: keyless UDP is refused off \
         loopback (configure udp.keys.<family>)"
    );
    let e = transport
        .publisher::<trocar_shared::Reply>()
        .err()
        .expect("refused")
        .to_string();
    assert!(e.starts_with("udp.peer_address: 192.168.10.2 is not loopback"), "{e}");
    // The bridge's keyless port is caught at load.
    let bridged = format!("{toml}[bridge]\nfrom_udp = [\"master_state\"]\n");
    assert!(
        err(&bridged)
            .starts_with("udp.keys.master: required for master_state: udp.bind_address 0.0.0.0 is not loopback"),
        "{}",
        err(&bridged)
    );
}
