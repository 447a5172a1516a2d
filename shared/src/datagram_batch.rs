//! Batched, non-blocking datagram receive: one `recvmmsg(2)` system call reads every datagram
//! waiting on a socket (up to the slots given), and the kernel reports with each one how many
//! datagrams it dropped because the socket's receive buffer was full (`SO_RXQ_OVFL`).
//!
//! Why: the control tick polls four UDP ports every millisecond. Under a flood of 100 000
//! datagrams/s, one `recvfrom` per datagram is ≈ 100 system calls per tick, and each entry and
//! exit is a point at which a loaded scheduler can take the core away; one call per port is four.
//! What the kernel dropped before the read is counted too, so a flood is accounted for in full
//! (datagrams read + datagrams the kernel dropped = datagrams that arrived).
//!
//! Linux only (the control PC runs Debian, docs/operations.md). The headers point into the
//! receiver's own arrays, so they are re-pointed on every call (the receiver may have moved);
//! nothing allocates after [`DatagramBatch::new`].

use std::io;
use std::mem::{size_of, zeroed};
use std::net::{Ipv4Addr, Ipv6Addr, SocketAddr, SocketAddrV4, SocketAddrV6, UdpSocket};
use std::os::fd::AsRawFd;

/// Control-message space per datagram: one `cmsghdr` + a `u32` (the overflow counter), aligned;
/// 64 bytes leaves room for any other ancillary data the kernel might add.
const CONTROL_LEN: usize = 64;

/// One datagram of a batch: its length in its slot and its sender.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Datagram {
    /// Bytes written into the slot (a datagram longer than the slot is cut to the slot's length:
    /// give slots one byte longer than the largest valid datagram to detect that).
    pub len: usize,
    /// The sender.
    pub from: SocketAddr,
}

/// Reusable `recvmmsg` state for up to `N` datagrams per call.
pub struct DatagramBatch<const N: usize> {
    headers: [libc::mmsghdr; N],
    iovecs: [libc::iovec; N],
    addresses: [libc::sockaddr_storage; N],
    /// `u64` elements keep each control buffer aligned for `cmsghdr`.
    controls: [[u64; CONTROL_LEN / 8]; N],
    /// The socket's cumulative overflow counter when last seen (the kernel's is a wrapping u32).
    overflow_seen: Option<u32>,
}

// SAFETY: the raw pointers in `headers` and `iovecs` are scratch: `receive` rewrites every one
// it passes to the kernel, from its own `&mut` arguments, before the call and uses none after
// it returns. No pointer outlives a call, so the batch may move to another thread (the clock
// exchange's threads own their subscribers).
unsafe impl<const N: usize> Send for DatagramBatch<N> {}

impl<const N: usize> std::fmt::Debug for DatagramBatch<N> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DatagramBatch")
            .field("capacity", &N)
            .field("overflow_seen", &self.overflow_seen)
            .finish()
    }
}

/// What one [`DatagramBatch::receive`] call read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BatchRead {
    /// Datagrams read into the first `count` slots.
    pub count: usize,
    /// Datagrams the kernel dropped (full receive buffer) since the previous datagram this
    /// batch read, as far as the datagrams of this call report it.
    pub kernel_dropped: u64,
}

impl<const N: usize> DatagramBatch<N> {
    /// A batch for `socket`; turns on the socket's overflow counter (`SO_RXQ_OVFL`). Boxed: the
    /// headers and addresses are a few kilobytes, and the subscriber holding it moves.
    pub fn new(socket: &UdpSocket) -> io::Result<Box<Self>> {
        let on: libc::c_int = 1;
        // SAFETY: a valid fd and a c_int option value of the right size.
        let rc = unsafe {
            libc::setsockopt(
                socket.as_raw_fd(),
                libc::SOL_SOCKET,
                libc::SO_RXQ_OVFL,
                (&on as *const libc::c_int).cast(),
                size_of::<libc::c_int>() as libc::socklen_t,
            )
        };
        if rc != 0 {
            return Err(io::Error::last_os_error());
        }
        // SAFETY: every field is plain old data for which all-zero bytes are a valid value.
        Ok(Box::new(unsafe { zeroed() }))
    }

    /// Read the waiting datagrams without blocking: datagram `i` goes to
    /// `slots[i * slot_len .. (i + 1) * slot_len]` and is described by `out[i]`. Reads at most
    /// `min(N, slots.len() / slot_len, out.len())`. Returns 0 datagrams when none is waiting.
    pub fn receive(
        &mut self,
        socket: &UdpSocket,
        slots: &mut [u8],
        slot_len: usize,
        out: &mut [Datagram],
    ) -> io::Result<BatchRead> {
        let n = N.min(slots.len() / slot_len.max(1)).min(out.len());
        for i in 0..n {
            self.iovecs[i] = libc::iovec {
                iov_base: slots[i * slot_len..].as_mut_ptr().cast(),
                iov_len: slot_len,
            };
            let h = &mut self.headers[i].msg_hdr;
            h.msg_name = (&mut self.addresses[i] as *mut libc::sockaddr_storage).cast();
            h.msg_namelen = size_of::<libc::sockaddr_storage>() as libc::socklen_t;
            h.msg_iov = &mut self.iovecs[i];
            h.msg_iovlen = 1;
            h.msg_control = self.controls[i].as_mut_ptr().cast();
            h.msg_controllen = CONTROL_LEN as _;
            h.msg_flags = 0;
            self.headers[i].msg_len = 0;
        }
        let count = loop {
            // SAFETY: the first n headers point into live buffers of this batch and `slots`,
            // with the lengths set above; MSG_DONTWAIT makes the call non-blocking.
            let rc = unsafe {
                libc::recvmmsg(
                    socket.as_raw_fd(),
                    self.headers.as_mut_ptr(),
                    n as libc::c_uint,
                    libc::MSG_DONTWAIT,
                    std::ptr::null_mut(),
                )
            };
            if rc >= 0 {
                break rc as usize;
            }
            let e = io::Error::last_os_error();
            match e.kind() {
                io::ErrorKind::WouldBlock => break 0,
                io::ErrorKind::Interrupted => continue,
                // An ICMP error of an earlier send surfaces here; it consumed nothing, try again.
                io::ErrorKind::ConnectionRefused => continue,
                _ => return Err(e),
            }
        };
        let mut kernel_dropped = 0;
        for (i, datagram) in out.iter_mut().enumerate().take(count) {
            *datagram = Datagram {
                len: self.headers[i].msg_len as usize,
                from: socket_addr(&self.addresses[i]),
            };
            if let Some(total) = self.overflow_counter(i) {
                let previous = self.overflow_seen.unwrap_or(0);
                kernel_dropped += u64::from(total.wrapping_sub(previous));
                self.overflow_seen = Some(total);
            }
        }
        Ok(BatchRead { count, kernel_dropped })
    }

    /// The `SO_RXQ_OVFL` counter delivered with datagram `i`, if the kernel sent one (it does
    /// once the socket has dropped anything).
    fn overflow_counter(&self, i: usize) -> Option<u32> {
        let h = &self.headers[i].msg_hdr;
        // SAFETY: `h` is a header the kernel filled; the CMSG macros stay within msg_controllen.
        unsafe {
            let mut c = libc::CMSG_FIRSTHDR(h);
            while !c.is_null() {
                if (*c).cmsg_level == libc::SOL_SOCKET && (*c).cmsg_type == libc::SO_RXQ_OVFL {
                    return Some(std::ptr::read_unaligned(libc::CMSG_DATA(c).cast::<u32>()));
                }
                c = libc::CMSG_NXTHDR(h, c);
            }
        }
        None
    }
}

/// The sender address the kernel wrote.
fn socket_addr(s: &libc::sockaddr_storage) -> SocketAddr {
    match s.ss_family as libc::c_int {
        libc::AF_INET6 => {
            // SAFETY: the family says the storage holds a sockaddr_in6.
            let a = unsafe { &*(s as *const libc::sockaddr_storage).cast::<libc::sockaddr_in6>() };
            SocketAddr::V6(SocketAddrV6::new(
                Ipv6Addr::from(a.sin6_addr.s6_addr),
                u16::from_be(a.sin6_port),
                a.sin6_flowinfo,
                a.sin6_scope_id,
            ))
        }
        _ => {
            // SAFETY: a UDP/IPv4 socket's storage holds a sockaddr_in.
            let a = unsafe { &*(s as *const libc::sockaddr_storage).cast::<libc::sockaddr_in>() };
            SocketAddr::V4(SocketAddrV4::new(
                Ipv4Addr::from(u32::from_be(a.sin_addr.s_addr)),
                u16::from_be(a.sin_port),
            ))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_call_reads_every_waiting_datagram_with_its_sender_and_length() {
        let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut batch = DatagramBatch::<8>::new(&rx).unwrap();
        for k in 0..5u8 {
            tx.send_to(&vec![k; 10 + k as usize], rx.local_addr().unwrap()).unwrap();
        }
        let mut slots = [0u8; 8 * 32];
        let mut out = [Datagram {
            len: 0,
            from: rx.local_addr().unwrap(),
        }; 8];
        // Loopback delivers synchronously: all five are queued when send_to returns.
        let read = batch.receive(&rx, &mut slots, 32, &mut out).unwrap();
        assert_eq!(read.count, 5);
        assert_eq!(read.kernel_dropped, 0);
        for k in 0..5 {
            assert_eq!(out[k].len, 10 + k);
            assert_eq!(out[k].from, tx.local_addr().unwrap());
            assert!(slots[k * 32..k * 32 + out[k].len].iter().all(|b| *b == k as u8));
        }
        assert_eq!(batch.receive(&rx, &mut slots, 32, &mut out).unwrap().count, 0);
    }

    #[test]
    fn a_datagram_longer_than_its_slot_is_cut_to_the_slot_so_the_caller_sees_it() {
        let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut batch = DatagramBatch::<2>::new(&rx).unwrap();
        tx.send_to(&[7u8; 100], rx.local_addr().unwrap()).unwrap();
        let mut slots = [0u8; 2 * 16];
        let mut out = [Datagram {
            len: 0,
            from: rx.local_addr().unwrap(),
        }; 2];
        let read = batch.receive(&rx, &mut slots, 16, &mut out).unwrap();
        assert_eq!((read.count, out[0].len), (1, 16));
    }

    #[test]
    fn datagrams_the_kernel_dropped_from_a_full_buffer_are_counted() {
        let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let size: libc::c_int = 4096; // the kernel doubles it and keeps a minimum
                                      // SAFETY: a valid fd and option value.
        unsafe {
            libc::setsockopt(
                rx.as_raw_fd(),
                libc::SOL_SOCKET,
                libc::SO_RCVBUF,
                (&size as *const libc::c_int).cast(),
                size_of::<libc::c_int>() as libc::socklen_t,
            );
        }
        let mut batch = DatagramBatch::<64>::new(&rx).unwrap();
        let sent = 2000u64;
        for _ in 0..sent {
            tx.send_to(&[1u8; 200], rx.local_addr().unwrap()).unwrap();
        }
        let mut slots = vec![0u8; 64 * 256];
        let mut out = [Datagram {
            len: 0,
            from: rx.local_addr().unwrap(),
        }; 64];
        let (mut read, mut dropped) = (0u64, 0u64);
        let mut drain = |batch: &mut DatagramBatch<64>| loop {
            let r = batch.receive(&rx, &mut slots, 256, &mut out).unwrap();
            if r.count == 0 {
                break;
            }
            read += r.count as u64;
            dropped += r.kernel_dropped;
        };
        drain(&mut batch);
        // A datagram carries the drop count from when it was queued: the ones that filled the
        // buffer came before the drops, so one more datagram brings the total.
        tx.send_to(&[1u8; 200], rx.local_addr().unwrap()).unwrap();
        drain(&mut batch);
        assert!(read < sent / 2, "read {read}: the buffer was not small");
        assert_eq!(read + dropped, sent + 1, "read {read} + dropped {dropped}");
    }
}
