//! Transport configuration (TOML), validated on load with errors that name the field and rule.
//!
//! ```toml
//! transport = "iceoryx2"            # or "udp"; the bridge uses both sections regardless
//!
//! [iceoryx2]
//! service_prefix = "trocar"         # services are "<prefix>/<message>", e.g. trocar/trocar_estimate
//!
//! [udp]
//! bind_address = "127.0.0.1"        # where subscribers listen
//! peer_address = "127.0.0.1"        # where publishers send
//! key_file = "/etc/trocar/psk.hex"  # optional; omit for unauthenticated frames
//!
//! [udp.ports]                       # one port per message type
//! trocar_estimate = 47101
//!
//! [age_limits_ms]                   # staleness limits per message type
//! trocar_estimate = 100
//!
//! [bridge]
//! to_udp = ["trocar_estimate", "task_path"]
//! from_udp = ["control_telemetry"]
//! ```
//!
//! Every section and key has a default (below), so an empty file is a valid local config.
//! Unknown keys are errors (`deny_unknown_fields`): a typo must not silently fall back to a
//! default in a surgical setup.

use std::net::{IpAddr, SocketAddr};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::frame::MIN_KEY_LEN;
use crate::messages::MessageKind;
use crate::staleness::AgeLimit;

/// A config that failed to load: the dotted field and the rule it broke.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {rule}")]
pub struct ConfigError {
    /// Dotted path, e.g. `udp.ports.trocar_estimate`.
    pub field: String,
    /// What is wrong, e.g. `must be 1..=65535`.
    pub rule: String,
}

impl ConfigError {
    fn new(field: impl Into<String>, rule: impl Into<String>) -> Self {
        ConfigError {
            field: field.into(),
            rule: rule.into(),
        }
    }
}

/// Which transport `Transport::publisher`/`subscriber` use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TransportKind {
    /// Shared memory on this machine.
    #[default]
    Iceoryx2,
    /// Datagrams to and from another machine.
    Udp,
}

/// The whole transport configuration.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Transport used by `Transport`.
    pub transport: TransportKind,
    /// iceoryx2 settings.
    pub iceoryx2: Iceoryx2Config,
    /// UDP settings.
    pub udp: UdpConfig,
    /// Staleness limits.
    pub age_limits_ms: PerMessage<u64>,
    /// What `trocar-bridge` forwards.
    pub bridge: BridgeConfig,
}

/// iceoryx2 settings.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Iceoryx2Config {
    /// Services are named `<service_prefix>/<message name>`.
    pub service_prefix: String,
}

impl Default for Iceoryx2Config {
    fn default() -> Self {
        Iceoryx2Config {
            service_prefix: "trocar".into(),
        }
    }
}

/// UDP settings.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UdpConfig {
    /// Address subscribers bind to.
    pub bind_address: String,
    /// Address publishers send to.
    pub peer_address: String,
    /// Pre-shared key file (hex or raw, ≥ 32 bytes). Relative paths are relative to the
    /// working directory. Absent = unauthenticated frames.
    pub key_file: Option<PathBuf>,
    /// One port per message type.
    pub ports: PerMessage<u16>,
}

impl Default for UdpConfig {
    fn default() -> Self {
        UdpConfig {
            bind_address: "127.0.0.1".into(),
            peer_address: "127.0.0.1".into(),
            key_file: None,
            ports: PerMessage {
                trocar_estimate: 47101,
                task_path: 47102,
                control_telemetry: 47103,
                master_state: 47104,
                command: 47105,
                reply: 47106,
            },
        }
    }
}

/// What the bridge forwards, by message name.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BridgeConfig {
    /// Read from iceoryx2 on this machine, send over UDP.
    pub to_udp: Vec<String>,
    /// Receive over UDP, publish on iceoryx2 on this machine.
    pub from_udp: Vec<String>,
}

/// One value per message type.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PerMessage<T> {
    /// For [`crate::TrocarEstimate`].
    pub trocar_estimate: T,
    /// For [`crate::TaskPath`].
    pub task_path: T,
    /// For [`crate::ControlTelemetry`].
    pub control_telemetry: T,
    /// For [`crate::MasterState`].
    pub master_state: T,
    /// For [`crate::Command`].
    pub command: T,
    /// For [`crate::Reply`].
    pub reply: T,
}

impl<T: Copy> PerMessage<T> {
    /// The value for `kind`.
    pub fn get(&self, kind: MessageKind) -> T {
        match kind {
            MessageKind::TrocarEstimate => self.trocar_estimate,
            MessageKind::TaskPath => self.task_path,
            MessageKind::ControlTelemetry => self.control_telemetry,
            MessageKind::MasterState => self.master_state,
            MessageKind::Command => self.command,
            MessageKind::Reply => self.reply,
        }
    }

    /// Set the value for `kind`.
    pub fn set(&mut self, kind: MessageKind, value: T) {
        let slot = match kind {
            MessageKind::TrocarEstimate => &mut self.trocar_estimate,
            MessageKind::TaskPath => &mut self.task_path,
            MessageKind::ControlTelemetry => &mut self.control_telemetry,
            MessageKind::MasterState => &mut self.master_state,
            MessageKind::Command => &mut self.command,
            MessageKind::Reply => &mut self.reply,
        };
        *slot = value;
    }
}

/// Default age limits, ms. Vision runs at 30–60 fps with ~30 ms latency (vision-ipc.md §5), so
/// 100 ms is three missed frames; the master streams at 1 kHz and the dVRK's teleop watchdog
/// is 30 ms; paths are re-sent when the board moves, commands are events that must not be
/// acted on late.
impl Default for PerMessage<u64> {
    fn default() -> Self {
        PerMessage {
            trocar_estimate: 100,
            task_path: 5_000,
            control_telemetry: 100,
            master_state: 30,
            command: 500,
            reply: 1_000,
        }
    }
}

impl Default for PerMessage<u16> {
    fn default() -> Self {
        UdpConfig::default().ports
    }
}

/// Longest accepted age limit: a minute-old sample is never "fresh" for a controller.
const MAX_AGE_LIMIT_MS: u64 = 60_000;

impl Config {
    /// Parse and validate TOML text.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let config: Config = toml::from_str(text).map_err(|e| {
            let field = e
                .span()
                .map(|s| field_at(text, s.start))
                .unwrap_or_else(|| "<config>".into());
            ConfigError::new(field, e.message().trim().to_string())
        })?;
        config.validate()?;
        Ok(config)
    }

    /// Read, parse and validate a TOML file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text =
            std::fs::read_to_string(path).map_err(|e| ConfigError::new(path.display().to_string(), e.to_string()))?;
        Self::from_toml(&text)
    }

    /// The config as TOML (e.g. for a run folder's config snapshot).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("Config always serialises")
    }

    /// Check every rule; the first broken one is returned.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let prefix = &self.iceoryx2.service_prefix;
        let prefix_ok = (1..=64).contains(&prefix.len())
            && prefix.bytes().all(|b| b.is_ascii_alphanumeric() || b"_-/".contains(&b))
            && !prefix.starts_with('/')
            && !prefix.ends_with('/');
        if !prefix_ok {
            return Err(ConfigError::new(
                "iceoryx2.service_prefix",
                "must be 1..=64 characters of A-Z a-z 0-9 _ - /, not starting or ending with /",
            ));
        }
        parse_ip(&self.udp.bind_address, "udp.bind_address")?;
        parse_ip(&self.udp.peer_address, "udp.peer_address")?;
        for kind in MessageKind::ALL {
            if self.udp.ports.get(*kind) == 0 {
                return Err(ConfigError::new(
                    format!("udp.ports.{}", kind.name()),
                    "must be 1..=65535",
                ));
            }
            let limit = self.age_limits_ms.get(*kind);
            if !(1..=MAX_AGE_LIMIT_MS).contains(&limit) {
                return Err(ConfigError::new(
                    format!("age_limits_ms.{}", kind.name()),
                    "must be 1..=60000",
                ));
            }
        }
        for (i, a) in MessageKind::ALL.iter().enumerate() {
            for b in &MessageKind::ALL[i + 1..] {
                if self.udp.ports.get(*a) == self.udp.ports.get(*b) {
                    return Err(ConfigError::new(
                        format!("udp.ports.{}", b.name()),
                        format!("must differ from udp.ports.{}", a.name()),
                    ));
                }
            }
        }
        for (list, field) in [
            (&self.bridge.to_udp, "bridge.to_udp"),
            (&self.bridge.from_udp, "bridge.from_udp"),
        ] {
            for name in list {
                if MessageKind::from_name(name).is_none() {
                    return Err(ConfigError::new(
                        field,
                        format!("unknown message {name:?}; expected one of trocar_estimate, task_path, control_telemetry, master_state, command, reply"),
                    ));
                }
            }
        }
        if let Some(name) = self.bridge.to_udp.iter().find(|n| self.bridge.from_udp.contains(n)) {
            return Err(ConfigError::new(
                "bridge.from_udp",
                format!("{name:?} is also in bridge.to_udp; a message may cross in one direction only (it would loop)"),
            ));
        }
        if let Some(path) = &self.udp.key_file {
            load_key(path)?;
        }
        Ok(())
    }

    /// Where publishers of `kind` send.
    pub fn udp_peer(&self, kind: MessageKind) -> SocketAddr {
        let ip = parse_ip(&self.udp.peer_address, "udp.peer_address").expect("validated");
        SocketAddr::new(ip, self.udp.ports.get(kind))
    }

    /// Where subscribers of `kind` bind.
    pub fn udp_bind(&self, kind: MessageKind) -> SocketAddr {
        let ip = parse_ip(&self.udp.bind_address, "udp.bind_address").expect("validated");
        SocketAddr::new(ip, self.udp.ports.get(kind))
    }

    /// The age limit for `kind`.
    pub fn age_limit(&self, kind: MessageKind) -> AgeLimit {
        AgeLimit::from_ms(self.age_limits_ms.get(kind))
    }

    /// The pre-shared key, if configured.
    pub fn udp_key(&self) -> Result<Option<Vec<u8>>, ConfigError> {
        self.udp.key_file.as_deref().map(load_key).transpose()
    }

    /// The message kinds named in `bridge.to_udp` and `bridge.from_udp`.
    pub fn bridge_kinds(&self) -> (Vec<MessageKind>, Vec<MessageKind>) {
        let parse = |v: &Vec<String>| v.iter().filter_map(|n| MessageKind::from_name(n)).collect();
        (parse(&self.bridge.to_udp), parse(&self.bridge.from_udp))
    }
}

/// The dotted key path of the TOML line containing byte `offset`: the nearest `[section]`
/// header above it joined with the key before `=`.
fn field_at(text: &str, offset: usize) -> String {
    let offset = offset.min(text.len());
    let line_start = text[..offset].rfind('\n').map_or(0, |i| i + 1);
    let line = text[line_start..].lines().next().unwrap_or("");
    let key = line.split('=').next().unwrap_or("").trim();
    let section = text[..line_start]
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| l.starts_with('['))
        .map(|l| l.trim_matches(|c| c == '[' || c == ']').trim());
    match (section, key.starts_with('[')) {
        (_, true) => key.trim_matches(|c| c == '[' || c == ']').trim().to_string(),
        (Some(section), false) if !key.is_empty() => format!("{section}.{key}"),
        (None, false) if !key.is_empty() => key.to_string(),
        _ => "<config>".into(),
    }
}

fn parse_ip(text: &str, field: &str) -> Result<IpAddr, ConfigError> {
    text.parse()
        .map_err(|_| ConfigError::new(field, format!("{text:?} is not an IPv4 or IPv6 address")))
}

/// Read a pre-shared key file: hex if it contains only hex digits (surrounding whitespace
/// ignored), raw bytes otherwise; at least [`MIN_KEY_LEN`] bytes after decoding.
pub fn load_key(path: &Path) -> Result<Vec<u8>, ConfigError> {
    const FIELD: &str = "udp.key_file";
    let bytes = std::fs::read(path).map_err(|e| ConfigError::new(FIELD, format!("{}: {e}", path.display())))?;
    let text = std::str::from_utf8(&bytes).map(str::trim).unwrap_or("");
    let is_hex = !text.is_empty() && text.bytes().all(|b| b.is_ascii_hexdigit());
    let key = if is_hex {
        if text.len() % 2 != 0 {
            return Err(ConfigError::new(
                FIELD,
                format!("{}: hex key has an odd number of digits", path.display()),
            ));
        }
        (0..text.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&text[i..i + 2], 16).expect("checked hex digits"))
            .collect()
    } else {
        bytes
    };
    if key.len() < MIN_KEY_LEN {
        return Err(ConfigError::new(
            FIELD,
            format!(
                "{}: key is {} bytes ({}), must be at least {MIN_KEY_LEN}",
                path.display(),
                key.len(),
                if is_hex { "hex" } else { "raw" }
            ),
        ));
    }
    Ok(key)
}
