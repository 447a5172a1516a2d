//! The PC side's UDP socket: bind the FRI port, wait for a measurement (with a timeout), answer
//! it to the address it came from (reference §1.5: the KRC is the client; the remote replies to
//! the source of the last MSR).
//!
//! The receive buffer is larger than any FRI datagram so an oversized one is seen and refused,
//! not silently truncated to 916 bytes. After [`FriServer::bind`] nothing allocates: the
//! timeout is set once on the socket (`SO_RCVTIMEO`), and both buffers live in the struct.

use super::codec::{CmdPacket, FriDecodeError, MsrPacket, CMD_SIZE, MSR_SIZE};
use std::io::{self, ErrorKind};
use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;

/// What one [`FriServer::recv`] produced.
// Inline on purpose: boxing the large variant would put a heap allocation on the hot path.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Received {
    /// A valid measurement.
    Msr(MsrPacket),
    /// Nothing arrived within the timeout.
    Timeout,
    /// A datagram that is not an FRI measurement (wrong size, id or packetSize); dropped and
    /// counted, never answered.
    Rejected(FriDecodeError),
}

/// Counters of the socket layer.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ServerCounters {
    pub received: u64,
    /// Valid measurements that were already superseded by a newer one waiting in the socket
    /// (this process was descheduled): skipped, never answered.
    pub superseded: u64,
    pub rejected: u64,
    pub timeouts: u64,
    pub sent: u64,
    pub send_errors: u64,
}

pub struct FriServer {
    socket: UdpSocket,
    peer: Option<SocketAddr>,
    rx: [u8; 2048],
    tx: [u8; CMD_SIZE],
    pub counters: ServerCounters,
}

impl FriServer {
    /// Bind `addr` (port 0: ephemeral, see [`FriServer::local_addr`]); `recv` waits at most
    /// `timeout` for a datagram.
    pub fn bind(addr: SocketAddr, timeout: Duration) -> io::Result<Self> {
        let socket = UdpSocket::bind(addr)?;
        socket.set_read_timeout(Some(timeout.max(Duration::from_micros(1))))?;
        Ok(Self {
            socket,
            peer: None,
            rx: [0; 2048],
            tx: [0; CMD_SIZE],
            counters: ServerCounters::default(),
        })
    }

    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    /// The KRC's address (source of the last valid measurement).
    pub fn peer(&self) -> Option<SocketAddr> {
        self.peer
    }

    /// Block until a datagram arrives or the timeout passes (this is the FRI clock).
    ///
    /// A measurement is answered only if it is the newest one waiting: when this process was
    /// descheduled and several MSRs queued up, the older ones are skipped (counted in
    /// `superseded`) — the KRC only takes the answer to its current cycle, and answering a
    /// backlog would let the torque move several rate-limit steps between two answers it takes.
    pub fn recv(&mut self) -> io::Result<Received> {
        match self.socket.recv_from(&mut self.rx) {
            Ok((len, from)) => match MsrPacket::decode(&self.rx[..len]) {
                Ok(mut msr) => {
                    self.counters.received += 1;
                    self.peer = Some(from);
                    while let Some((newer, newer_from)) = self.try_recv_newer() {
                        self.counters.superseded += 1;
                        msr = newer;
                        self.peer = Some(newer_from);
                    }
                    Ok(Received::Msr(msr))
                }
                Err(e) => {
                    self.counters.rejected += 1;
                    Ok(Received::Rejected(e))
                }
            },
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
                ) =>
            {
                self.counters.timeouts += 1;
                Ok(Received::Timeout)
            }
            Err(e) => Err(e),
        }
    }

    /// A further valid measurement already waiting in the socket (never blocks). Anything else
    /// waiting is left for the next [`FriServer::recv`], which rejects and counts it.
    fn try_recv_newer(&mut self) -> Option<(MsrPacket, SocketAddr)> {
        let mut peek = [0u8; 1];
        // MSG_PEEK | MSG_DONTWAIT: is a datagram waiting, and is it MSR-sized? (No allocation,
        // no blocking; the socket's timeout stays as it is.)
        let mut storage: libc::sockaddr_storage = unsafe { std::mem::zeroed() };
        let mut addr_len = std::mem::size_of::<libc::sockaddr_storage>() as libc::socklen_t;
        // SAFETY: valid buffers of the given lengths; the fd belongs to `self.socket`.
        let n = unsafe {
            libc::recvfrom(
                std::os::fd::AsRawFd::as_raw_fd(&self.socket),
                peek.as_mut_ptr().cast(),
                0,
                libc::MSG_PEEK | libc::MSG_DONTWAIT | libc::MSG_TRUNC,
                (&mut storage as *mut libc::sockaddr_storage).cast(),
                &mut addr_len,
            )
        };
        if n != MSR_SIZE as isize {
            return None;
        }
        let (len, from) = self.socket.recv_from(&mut self.rx).ok()?;
        match MsrPacket::decode(&self.rx[..len]) {
            Ok(msr) => Some((msr, from)),
            Err(_) => {
                self.counters.rejected += 1;
                None
            }
        }
    }

    /// Send `cmd` to the sender of the last measurement (no-op before the first one).
    pub fn reply(&mut self, cmd: &CmdPacket) -> io::Result<()> {
        let Some(peer) = self.peer else { return Ok(()) };
        cmd.encode(&mut self.tx);
        match self.socket.send_to(&self.tx, peer) {
            Ok(_) => {
                self.counters.sent += 1;
                Ok(())
            }
            Err(e) => {
                self.counters.send_errors += 1;
                Err(e)
            }
        }
    }
}
