//! The UDP frame: a fixed header, the bincode payload and an optional HMAC-SHA256 tag.
//!
//! ```text
//! offset size field
//!      0    4 magic        b"TRCR"
//!      4    1 version      PROTOCOL_VERSION
//!      5    1 message type MessageKind code
//!      6    1 flags        bit 0 = TAGGED (a 32-byte tag follows the payload); others 0
//!      7    1 reserved     0
//!      8    8 sequence     sender wall-clock µs at send, strictly increasing (u64 LE),
//!                          see `crate::replay`
//!     16    8 timestamp    sender CLOCK_MONOTONIC ns at send (u64 LE)
//!     24    4 payload len  bytes of payload (u32 LE), must equal the type's encoded length
//!     28    n payload      bincode (`messages::WIRE`) of the message
//!   28+n   32 tag          HMAC-SHA256(K_msg, header ‖ payload), only if TAGGED
//! ```
//!
//! `K_msg` is derived from the message family's key ([`crate::keys::message_key`]), so a tag
//! made with another family's key (the vision PC's, say) never verifies on a `Command`. The
//! tag covers the header, so flags, type and sequence cannot be changed or stripped without
//! detection. Version 2 (this one) differs from 1 in the sequence (wall-clock µs, checked
//! against the receiver's clock) and the per-family key; a version-1 frame is `bad_version`. [`FrameCodec::open`] checks in the order of the table and stops at the
//! first failure, returning its [`DropReason`]; it reads only the given slice, never panics and
//! never allocates.

use hmac::{Hmac, Mac};
use sha2::Sha256;

use crate::drops::DropReason;
use crate::messages::{MessageKind, MAX_PAYLOAD_LEN};

/// The first four bytes of every frame.
pub const MAGIC: [u8; 4] = *b"TRCR";
/// The frame layout version this build reads and writes.
pub const PROTOCOL_VERSION: u8 = 2;
/// Header length in bytes.
pub const HEADER_LEN: usize = 28;
/// HMAC-SHA256 tag length in bytes.
pub const TAG_LEN: usize = 32;
/// Largest frame: header, the largest payload, tag. Stays below a 1500-byte Ethernet MTU
/// (1472 bytes of UDP payload).
pub const MAX_FRAME_LEN: usize = HEADER_LEN + MAX_PAYLOAD_LEN + TAG_LEN;
/// Flag bit: a tag follows the payload.
pub const FLAG_TAGGED: u8 = 0b0000_0001;
/// Shortest accepted pre-shared key: 32 bytes, the HMAC-SHA256 output size (RFC 2104 §3).
pub const MIN_KEY_LEN: usize = 32;

type HmacSha256 = Hmac<Sha256>;

/// The parsed header of a frame that passed [`FrameCodec::open`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameHeader {
    /// Message type.
    pub kind: MessageKind,
    /// Whether the frame was tagged (and the tag verified).
    pub tagged: bool,
    /// Sender's frame sequence number.
    pub seq: u64,
    /// Sender's `CLOCK_MONOTONIC` ns at send.
    pub stamp_ns: u64,
    /// Payload length.
    pub payload_len: usize,
}

impl FrameHeader {
    /// A placeholder for fixed arrays of headers (never a checked frame's header).
    pub const EMPTY: FrameHeader = FrameHeader {
        kind: MessageKind::TrocarEstimate,
        tagged: false,
        seq: 0,
        stamp_ns: 0,
        payload_len: 0,
    };
}

/// Writes and checks frames, with or without a pre-shared key.
///
/// The HMAC key schedule is computed once here; each frame clones the keyed state on the stack.
#[derive(Clone)]
pub struct FrameCodec {
    mac: Option<HmacSha256>,
}

impl std::fmt::Debug for FrameCodec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Never print key material.
        f.debug_struct("FrameCodec")
            .field("authenticated", &self.mac.is_some())
            .finish()
    }
}

/// A pre-shared key shorter than [`MIN_KEY_LEN`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("key is {0} bytes, must be at least {MIN_KEY_LEN}")]
pub struct KeyTooShort(pub usize);

impl FrameCodec {
    /// Frames without a tag (trusted loopback only).
    pub fn unauthenticated() -> Self {
        FrameCodec { mac: None }
    }

    /// Frames of `kind` tagged under the key derived from its family's key `family_key`
    /// (at least [`MIN_KEY_LEN`] bytes) — what the transport uses.
    pub fn for_message(family_key: &[u8], kind: MessageKind) -> Result<Self, KeyTooShort> {
        if family_key.len() < MIN_KEY_LEN {
            return Err(KeyTooShort(family_key.len()));
        }
        Self::with_key(&crate::keys::message_key(family_key, kind))
    }

    /// Frames tagged with HMAC-SHA256 under `key` itself (at least [`MIN_KEY_LEN`] bytes), no
    /// derivation: for tests and tools that build frames by hand.
    pub fn with_key(key: &[u8]) -> Result<Self, KeyTooShort> {
        if key.len() < MIN_KEY_LEN {
            return Err(KeyTooShort(key.len()));
        }
        let mac = HmacSha256::new_from_slice(key).expect("HMAC accepts keys of any length");
        Ok(FrameCodec { mac: Some(mac) })
    }

    /// Whether frames carry and require a tag.
    pub fn is_authenticated(&self) -> bool {
        self.mac.is_some()
    }

    /// Length of a frame carrying `payload_len` bytes of payload with this codec.
    pub fn frame_len(&self, payload_len: usize) -> usize {
        HEADER_LEN + payload_len + if self.mac.is_some() { TAG_LEN } else { 0 }
    }

    /// Write header and tag around the payload already in
    /// `buf[HEADER_LEN..HEADER_LEN + payload_len]`; returns the frame length.
    /// `buf` must hold [`FrameCodec::frame_len`] bytes (a `[u8; MAX_FRAME_LEN]` always does).
    pub fn seal(&self, kind: MessageKind, seq: u64, stamp_ns: u64, payload_len: usize, buf: &mut [u8]) -> usize {
        let flags = if self.mac.is_some() { FLAG_TAGGED } else { 0 };
        buf[0..4].copy_from_slice(&MAGIC);
        buf[4] = PROTOCOL_VERSION;
        buf[5] = kind.code() as u8;
        buf[6] = flags;
        buf[7] = 0;
        buf[8..16].copy_from_slice(&seq.to_le_bytes());
        buf[16..24].copy_from_slice(&stamp_ns.to_le_bytes());
        buf[24..28].copy_from_slice(&(payload_len as u32).to_le_bytes());
        let body = HEADER_LEN + payload_len;
        if let Some(mac) = &self.mac {
            let mut mac = mac.clone();
            mac.update(&buf[..body]);
            buf[body..body + TAG_LEN].copy_from_slice(&mac.finalize().into_bytes());
            body + TAG_LEN
        } else {
            body
        }
    }

    /// Check `frame` as a frame of `expected` with exactly `expected_payload_len` payload bytes;
    /// on success return its header and payload slice. [`FrameCodec::check_header`] then
    /// [`FrameCodec::verify_tag`].
    pub fn open<'a>(
        &self,
        frame: &'a [u8],
        expected: MessageKind,
        expected_payload_len: usize,
    ) -> Result<(FrameHeader, &'a [u8]), DropReason> {
        let header = self.check_header(frame, expected, expected_payload_len)?;
        self.verify_tag(frame, &header)?;
        Ok((header, &frame[HEADER_LEN..HEADER_LEN + header.payload_len]))
    }

    /// Whether checking a frame that passed [`FrameCodec::check_header`] costs an HMAC.
    pub fn needs_verification(&self) -> bool {
        self.mac.is_some()
    }

    /// Every check of [`FrameCodec::open`] except the tag: cheap (no hashing), so a receiver
    /// can spend its HMAC budget only on frames that could be genuine. The returned header's
    /// sequence and stamp are *not yet authenticated*.
    pub fn check_header(
        &self,
        frame: &[u8],
        expected: MessageKind,
        expected_payload_len: usize,
    ) -> Result<FrameHeader, DropReason> {
        if frame.len() > MAX_FRAME_LEN {
            return Err(DropReason::Oversized);
        }
        if frame.len() < HEADER_LEN {
            return Err(DropReason::Truncated);
        }
        if frame[0..4] != MAGIC {
            return Err(DropReason::BadMagic);
        }
        if frame[4] != PROTOCOL_VERSION {
            return Err(DropReason::BadVersion);
        }
        let flags = frame[6];
        if flags & !FLAG_TAGGED != 0 || frame[7] != 0 {
            return Err(DropReason::BadFlags);
        }
        let kind = MessageKind::from_code(frame[5] as u32).ok_or(DropReason::BadType)?;
        if kind != expected {
            return Err(DropReason::BadType);
        }
        let payload_len = u32::from_le_bytes(le4(&frame[24..28])) as usize;
        if payload_len != expected_payload_len {
            return Err(DropReason::BadLength);
        }
        let tagged = flags & FLAG_TAGGED != 0;
        match (self.mac.is_some(), tagged) {
            (true, false) => return Err(DropReason::MissingTag),
            (false, true) => return Err(DropReason::UnexpectedTag),
            _ => {}
        }
        let want = self.frame_len(payload_len);
        if frame.len() < want {
            return Err(DropReason::Truncated);
        }
        if frame.len() > want {
            return Err(DropReason::BadLength);
        }
        Ok(FrameHeader {
            kind,
            tagged,
            seq: u64::from_le_bytes(le8(&frame[8..16])),
            stamp_ns: u64::from_le_bytes(le8(&frame[16..24])),
            payload_len,
        })
    }

    /// Verify the tag of `frame`, whose `header` came from [`FrameCodec::check_header`] on the
    /// same bytes (one HMAC-SHA256, constant-time compare). Nothing to do without a key.
    pub fn verify_tag(&self, frame: &[u8], header: &FrameHeader) -> Result<(), DropReason> {
        let body = HEADER_LEN + header.payload_len;
        if let Some(mac) = &self.mac {
            if frame.len() != body + TAG_LEN {
                return Err(DropReason::Truncated);
            }
            let mut mac = mac.clone();
            mac.update(&frame[..body]);
            // `verify_slice` compares in constant time.
            mac.verify_slice(&frame[body..]).map_err(|_| DropReason::BadTag)?;
        }
        Ok(())
    }
}

fn le4(b: &[u8]) -> [u8; 4] {
    let mut out = [0; 4];
    out.copy_from_slice(b);
    out
}

fn le8(b: &[u8]) -> [u8; 8] {
    let mut out = [0; 8];
    out.copy_from_slice(b);
    out
}
