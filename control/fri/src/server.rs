//! The PC side's UDP socket: bind the FRI port, wait for a measurement (with a timeout), answer
//! it to the KRC (reference §1.5: the KRC is the client; the remote replies to the source of its
//! MSRs).
//!
//! **Only the KRC speaks.** The KRC's address is configured (`robot.krc_addr`) or latched at the
//! first valid MSR and never changes afterwards. A datagram from any other address is counted
//! (`foreign`), never decoded into a measurement and never answered: one forged MSR from another
//! socket can neither steer the arm nor become the reply peer.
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
    /// A datagram from an address that is not the KRC's; dropped and counted, never answered.
    Foreign(SocketAddr),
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
    /// Datagrams from an address other than the KRC's.
    pub foreign: u64,
    pub sent: u64,
    pub send_errors: u64,
}

pub struct FriServer {
    socket: UdpSocket,
    /// The KRC: configured, or latched at the first valid MSR.
    peer: Option<SocketAddr>,
    rx: [u8; 2048],
    tx: [u8; CMD_SIZE],
    pub counters: ServerCounters,
}

impl FriServer {
    /// Bind `addr` (port 0: ephemeral, see [`FriServer::local_addr`]); `recv` waits at most
    /// `timeout` for a datagram. `krc`: the only address whose datagrams are read (`None`: the
    /// source of the first valid MSR, for good).
    pub fn bind(addr: SocketAddr, timeout: Duration, krc: Option<SocketAddr>) -> io::Result<Self> {
        let socket = UdpSocket::bind(addr)?;
        socket.set_read_timeout(Some(timeout.max(Duration::from_micros(1))))?;
        Ok(Self {
            socket,
            peer: krc,
            rx: [0; 2048],
            tx: [0; CMD_SIZE],
            counters: ServerCounters::default(),
        })
    }

    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    /// The KRC's address (configured, or the source of the first valid measurement).
    pub fn peer(&self) -> Option<SocketAddr> {
        self.peer
    }

    /// Whether a datagram from `from` may be read: the KRC's address, or any before it is known.
    fn is_krc(&self, from: SocketAddr) -> bool {
        self.peer.is_none_or(|p| p == from)
    }

    /// Block until a datagram arrives or the timeout passes (this is the FRI clock).
    ///
    /// A measurement is answered only if it is the newest one waiting: when this process was
    /// descheduled and several MSRs queued up, the older ones are skipped (counted in
    /// `superseded`) — the KRC only takes the answer to its current cycle, and answering a
    /// backlog would let the torque move several rate-limit steps between two answers it takes.
    pub fn recv(&mut self) -> io::Result<Received> {
        match self.socket.recv_from(&mut self.rx) {
            Ok((_, from)) if !self.is_krc(from) => {
                self.counters.foreign += 1;
                Ok(Received::Foreign(from))
            }
            Ok((len, from)) => match MsrPacket::decode(&self.rx[..len]) {
                Ok(mut msr) => {
                    self.counters.received += 1;
                    self.peer.get_or_insert(from);
                    while let Some(newer) = self.try_recv_newer() {
                        self.counters.superseded += 1;
                        msr = newer;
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

    /// A further valid measurement from the KRC already waiting in the socket (never blocks).
    /// Anything else waiting is left for the next [`FriServer::recv`], which counts it.
    fn try_recv_newer(&mut self) -> Option<MsrPacket> {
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
        if n != MSR_SIZE as isize || !self.is_krc(socket_addr(&storage)?) {
            return None;
        }
        let (len, _) = self.socket.recv_from(&mut self.rx).ok()?;
        match MsrPacket::decode(&self.rx[..len]) {
            Ok(msr) => Some(msr),
            Err(_) => {
                self.counters.rejected += 1;
                None
            }
        }
    }

    /// Send `cmd` to the KRC (no-op before its first measurement).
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

/// The address in a `sockaddr_storage` filled by `recvfrom` (IPv4 or IPv6).
fn socket_addr(storage: &libc::sockaddr_storage) -> Option<SocketAddr> {
    match i32::from(storage.ss_family) {
        libc::AF_INET => {
            // SAFETY: the family says the storage holds a sockaddr_in.
            let a = unsafe { &*(storage as *const libc::sockaddr_storage).cast::<libc::sockaddr_in>() };
            let ip = std::net::Ipv4Addr::from(u32::from_be(a.sin_addr.s_addr));
            Some(SocketAddr::from((ip, u16::from_be(a.sin_port))))
        }
        libc::AF_INET6 => {
            // SAFETY: the family says the storage holds a sockaddr_in6.
            let a = unsafe { &*(storage as *const libc::sockaddr_storage).cast::<libc::sockaddr_in6>() };
            let ip = std::net::Ipv6Addr::from(a.sin6_addr.s6_addr);
            Some(SocketAddr::from((ip, u16::from_be(a.sin6_port))))
        }
        _ => None,
    }
}
