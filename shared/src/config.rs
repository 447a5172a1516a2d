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
//! max_clock_offset_ms = 500         # frame sequence (sender wall clock) vs. ours
//! key_file = "/etc/trocar/shared.key"  # optional shortcut: vision + telemetry only
//!
//! [udp.keys]                        # one key file per message family (crate::keys), mode 0600
//! command = "/etc/trocar/command.key"      # Command, Reply
//! master = "/etc/trocar/master.key"        # MasterState
//! vision = "/etc/trocar/vision.key"        # TrocarEstimate, TaskPath
//! telemetry = "/etc/trocar/telemetry.key"  # ControlTelemetry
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
//! Without any key, UDP is unauthenticated and allowed on loopback only.
//! Unknown keys are errors (`deny_unknown_fields`): a typo must not silently fall back to a
//! default in a surgical setup.

use std::net::{IpAddr, SocketAddr};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::field_error::FieldError;
use crate::frame::MIN_KEY_LEN;
use crate::keys::Family;
use crate::messages::MessageKind;
use crate::staleness::AgeLimit;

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
    /// Shortcut: one pre-shared key file for the `vision` and `telemetry` families when
    /// `[udp.keys]` has no entry for them. Never used for `command` or `master` (a port of
    /// those with only this key is refused): the file sits on the vision PC, and its holder
    /// must not be able to steer the arm.
    pub key_file: Option<PathBuf>,
    /// One key file per message family.
    pub keys: KeyFiles,
    /// Largest accepted difference between a frame's sequence (the sender's wall clock, µs)
    /// and this machine's wall clock, ms (1..=60000). Covers the clock offset between the two
    /// PCs plus the network delay; see `crate::replay`.
    pub max_clock_offset_ms: u64,
    /// One port per message type.
    pub ports: PerMessage<u16>,
    /// The clock exchange's filter (`[udp.clock_sync]`, `crate::clock_sync`): when vision's
    /// offset to the daemon's clock is usable.
    pub clock_sync: crate::clock_sync::ClockSyncConfig,
}

/// `[udp.keys]`: a pre-shared key file per message family ([`Family`]); hex if the file is only
/// hex digits, else raw bytes; at least 32 bytes; readable by its owner only. Relative paths
/// are relative to the working directory.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KeyFiles {
    /// `Command` (UI → control) and `Reply` (control → UI).
    pub command: Option<PathBuf>,
    /// `MasterState` (haptic master → control).
    pub master: Option<PathBuf>,
    /// `TrocarEstimate` and `TaskPath` (vision → control).
    pub vision: Option<PathBuf>,
    /// `ControlTelemetry` (control → vision and tools).
    pub telemetry: Option<PathBuf>,
}

impl KeyFiles {
    /// The key file configured for `family`.
    pub fn get(&self, family: Family) -> Option<&Path> {
        match family {
            Family::Command => self.command.as_deref(),
            Family::Master => self.master.as_deref(),
            Family::Vision => self.vision.as_deref(),
            Family::Telemetry => self.telemetry.as_deref(),
        }
    }

    /// Set the key file of `family`.
    pub fn set(&mut self, family: Family, path: Option<PathBuf>) {
        let slot = match family {
            Family::Command => &mut self.command,
            Family::Master => &mut self.master,
            Family::Vision => &mut self.vision,
            Family::Telemetry => &mut self.telemetry,
        };
        *slot = path;
    }
}

/// Default `udp.max_clock_offset_ms`: NTP on a LAN keeps two PCs within ~1 ms; 500 ms leaves
/// room for a machine stalled for a few hundred ms (a shared CI box) without letting a withheld
/// frame live long.
pub const DEFAULT_MAX_CLOCK_OFFSET_MS: u64 = 500;

impl Default for UdpConfig {
    fn default() -> Self {
        UdpConfig {
            bind_address: "127.0.0.1".into(),
            peer_address: "127.0.0.1".into(),
            key_file: None,
            keys: KeyFiles::default(),
            max_clock_offset_ms: DEFAULT_MAX_CLOCK_OFFSET_MS,
            clock_sync: Default::default(),
            ports: PerMessage {
                trocar_estimate: 47101,
                task_path: 47102,
                control_telemetry: 47103,
                master_state: 47104,
                command: 47105,
                reply: 47106,
                clock_probe: 47107,
                clock_reply: 47108,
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
    /// For [`crate::ClockProbe`].
    pub clock_probe: T,
    /// For [`crate::ClockReply`].
    pub clock_reply: T,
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
            MessageKind::ClockProbe => self.clock_probe,
            MessageKind::ClockReply => self.clock_reply,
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
            MessageKind::ClockProbe => &mut self.clock_probe,
            MessageKind::ClockReply => &mut self.clock_reply,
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
            // An exchange is used the moment it arrives; an older reply is a late one.
            clock_probe: 1_000,
            clock_reply: 1_000,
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
    pub fn from_toml(text: &str) -> Result<Self, FieldError> {
        let config: Config = toml::from_str(text).map_err(|e| FieldError::from_toml(text, &e))?;
        config.validate()?;
        Ok(config)
    }

    /// Read, parse and validate a TOML file; every error names `path`.
    pub fn load(path: &Path) -> Result<Self, FieldError> {
        let text = std::fs::read_to_string(path).map_err(|e| FieldError::read(path, &e))?;
        Self::from_toml(&text).map_err(|e| e.in_file(path))
    }

    /// The config as TOML (e.g. for a run folder's config snapshot).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("Config always serialises")
    }

    /// Check every rule; the first broken one is returned.
    pub fn validate(&self) -> Result<(), FieldError> {
        let prefix = &self.iceoryx2.service_prefix;
        let prefix_ok = (1..=64).contains(&prefix.len())
            && prefix.bytes().all(|b| b.is_ascii_alphanumeric() || b"_-/".contains(&b))
            && !prefix.starts_with('/')
            && !prefix.ends_with('/');
        if !prefix_ok {
            return Err(FieldError::new(
                "iceoryx2.service_prefix",
                "must be 1..=64 characters of A-Z a-z 0-9 _ - /, not starting or ending with /",
            ));
        }
        parse_ip(&self.udp.bind_address, "udp.bind_address")?;
        parse_ip(&self.udp.peer_address, "udp.peer_address")?;
        for kind in MessageKind::ALL {
            if self.udp.ports.get(*kind) == 0 {
                return Err(FieldError::new(
                    format!("udp.ports.{}", kind.name()),
                    "must be 1..=65535",
                ));
            }
            let limit = self.age_limits_ms.get(*kind);
            if !(1..=MAX_AGE_LIMIT_MS).contains(&limit) {
                return Err(FieldError::new(
                    format!("age_limits_ms.{}", kind.name()),
                    "must be 1..=60000",
                ));
            }
        }
        for (i, a) in MessageKind::ALL.iter().enumerate() {
            for b in &MessageKind::ALL[i + 1..] {
                if self.udp.ports.get(*a) == self.udp.ports.get(*b) {
                    return Err(FieldError::new(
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
                    return Err(FieldError::new(
                        field,
                        format!("unknown message {name:?}; expected one of trocar_estimate, task_path, control_telemetry, master_state, command, reply"),
                    ));
                }
            }
        }
        if let Some(name) = self.bridge.to_udp.iter().find(|n| self.bridge.from_udp.contains(n)) {
            return Err(FieldError::new(
                "bridge.from_udp",
                format!("{name:?} is also in bridge.to_udp; a message may cross in one direction only (it would loop)"),
            ));
        }
        if !(1..=MAX_AGE_LIMIT_MS).contains(&self.udp.max_clock_offset_ms) {
            return Err(FieldError::new("udp.max_clock_offset_ms", "must be 1..=60000"));
        }
        self.udp.clock_sync.validate()?;
        self.validate_keys()
    }

    /// Every configured key file loads (exists, owner-only, ≥ 32 bytes) and no two families
    /// share a key; no keyless UDP off loopback.
    fn validate_keys(&self) -> Result<(), FieldError> {
        let mut loaded: Vec<(&'static str, Vec<u8>)> = Vec::new();
        if let Some(path) = &self.udp.key_file {
            loaded.push(("udp.key_file", load_key_file(path, "udp.key_file")?));
        }
        for family in Family::ALL {
            if let Some(path) = self.udp.keys.get(family) {
                let key = load_key_file(path, family.field())?;
                if let Some((other, _)) = loaded.iter().find(|(_, k)| *k == key) {
                    return Err(FieldError::new(
                        family.field(),
                        format!(
                            "{}: same key as {other}; every family needs its own key (a holder of one \
                             could otherwise sign the other's messages)",
                            path.display()
                        ),
                    ));
                }
                loaded.push((family.field(), key));
            }
        }
        let uses_udp = self.transport == TransportKind::Udp || !self.bridge.from_udp.is_empty();
        let bind = parse_ip(&self.udp.bind_address, "udp.bind_address")?;
        if uses_udp && loaded.is_empty() && !bind.is_loopback() {
            return Err(FieldError::new(
                "udp.bind_address",
                format!(
                    "{bind} is not loopback and no key is configured (udp.keys, udp.key_file): \
                     keyless UDP is refused off loopback"
                ),
            ));
        }
        // The bridge's ports are known now: check their keys at load, not at the first frame.
        let (to_udp, from_udp) = self.bridge_kinds();
        for kind in from_udp.iter().chain(&to_udp) {
            self.udp_key(*kind)?;
        }
        for kind in &from_udp {
            if self.udp_key(*kind)?.is_none() && !bind.is_loopback() {
                return Err(keyless_off_loopback(*kind, "udp.bind_address", bind));
            }
        }
        let peer = parse_ip(&self.udp.peer_address, "udp.peer_address")?;
        for kind in &to_udp {
            if self.udp_key(*kind)?.is_none() && !peer.is_loopback() {
                return Err(keyless_off_loopback(*kind, "udp.peer_address", peer));
            }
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

    /// The pre-shared key of `kind`'s family: `[udp.keys] <family>`, else `udp.key_file` for
    /// the families it may stand in for, else none (unauthenticated, loopback only). An error if
    /// the family is `command` or `master` and only `udp.key_file` is set: the shortcut never
    /// silently leaves commands unauthenticated, nor signs them with the vision PC's key.
    pub fn udp_key(&self, kind: MessageKind) -> Result<Option<Vec<u8>>, FieldError> {
        let family = Family::of(kind);
        if let Some(path) = self.udp.keys.get(family) {
            return load_key_file(path, family.field()).map(Some);
        }
        match &self.udp.key_file {
            Some(path) if family.shortcut_allowed() => load_key_file(path, "udp.key_file").map(Some),
            Some(_) => Err(FieldError::new(
                family.field(),
                format!(
                    "required for {} frames: udp.key_file is set but is never used for the {} family \
                     (it is shared with the vision PC, which must not be able to sign commands or \
                     master state)",
                    kind.name(),
                    family.name()
                ),
            )),
            None => Ok(None),
        }
    }

    /// The largest accepted frame clock offset, µs.
    pub fn max_clock_offset_us(&self) -> u64 {
        self.udp.max_clock_offset_ms * 1_000
    }

    /// The message kinds named in `bridge.to_udp` and `bridge.from_udp`.
    pub fn bridge_kinds(&self) -> (Vec<MessageKind>, Vec<MessageKind>) {
        let parse = |v: &Vec<String>| v.iter().filter_map(|n| MessageKind::from_name(n)).collect();
        (parse(&self.bridge.to_udp), parse(&self.bridge.from_udp))
    }
}

fn parse_ip(text: &str, field: &str) -> Result<IpAddr, FieldError> {
    text.parse()
        .map_err(|_| FieldError::new(field, format!("{text:?} is not an IPv4 or IPv6 address")))
}

fn keyless_off_loopback(kind: MessageKind, field: &str, ip: IpAddr) -> FieldError {
    let family = Family::of(kind);
    FieldError::new(
        family.field(),
        format!(
            "required for {}: {field} {ip} is not loopback, and keyless UDP is refused off loopback",
            kind.name()
        ),
    )
}

/// [`load_key_file`] for `udp.key_file`.
pub fn load_key(path: &Path) -> Result<Vec<u8>, FieldError> {
    load_key_file(path, "udp.key_file")
}

/// Read the pre-shared key file named by config field `field`: hex if it contains only hex
/// digits (surrounding whitespace ignored), raw bytes otherwise; at least [`MIN_KEY_LEN`]
/// bytes after decoding; refused if its group or others have any permission (mode & 0o077).
pub fn load_key_file(path: &Path, field: &str) -> Result<Vec<u8>, FieldError> {
    let file = std::fs::File::open(path).map_err(|e| FieldError::new(field, format!("{}: {e}", path.display())))?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = file
            .metadata()
            .map_err(|e| FieldError::new(field, format!("{}: {e}", path.display())))?
            .permissions()
            .mode();
        if mode & 0o077 != 0 {
            return Err(FieldError::new(
                field,
                format!(
                    "{}: mode {:04o} gives group/others access to the key; a key file must be \
                     readable by its owner only (mode & 0o077 == 0): chmod 600 {}",
                    path.display(),
                    mode & 0o7777,
                    path.display()
                ),
            ));
        }
    }
    let mut bytes = Vec::new();
    std::io::Read::read_to_end(&mut &file, &mut bytes)
        .map_err(|e| FieldError::new(field, format!("{}: {e}", path.display())))?;
    let text = std::str::from_utf8(&bytes).map(str::trim).unwrap_or("");
    let is_hex = !text.is_empty() && text.bytes().all(|b| b.is_ascii_hexdigit());
    let key = if is_hex {
        if !text.len().is_multiple_of(2) {
            return Err(FieldError::new(
                field,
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
        return Err(FieldError::new(
            field,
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
