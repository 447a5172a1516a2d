//! Config loading: defaults, and every rule rejected with a message naming the field.

use trocar_shared::config::load_key;
use trocar_shared::{Config, MessageKind, TransportKind};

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
    let dir = std::env::temp_dir().join(format!("trocar-shared-{}-keys", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let write = |name: &str, bytes: &[u8]| {
        let p = dir.join(name);
        std::fs::write(&p, bytes).unwrap();
        p
    };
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
