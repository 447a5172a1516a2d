//! KUKA LWR4+ Fast Research Interface (FRI 1.0): the wire codec and the remote (PC) side of the
//! protocol.

pub mod codec;
pub mod remote;
pub mod server;

pub use codec::{CmdPacket, FriDecodeError, FriQuality, FriState, MsrPacket, CMD_SIZE, MSR_SIZE};
