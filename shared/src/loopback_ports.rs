//! Free UDP ports on loopback for processes started together: the demo's daemon, vision and
//! robot, and the process tests.
//!
//! Why not `bind(127.0.0.1:0)` and release: such a port comes from the kernel's ephemeral range,
//! and once released the kernel may hand it to any socket that binds to port 0 or sends
//! unbound before the process it was meant for binds it (the demo saw `AddrInUse` on its
//! clock-probe port, once in 7 runs). The ports here come from below that range
//! (`/proc/sys/net/ipv4/ip_local_port_range`), where the kernel never allocates on its own; only
//! another caller asking for that very number can collide, and each port is checked free by
//! binding it first.

use std::collections::hash_map::RandomState;
use std::hash::{BuildHasher, Hasher};
use std::io;
use std::net::UdpSocket;

/// Lowest port handed out (below it sit registered services).
const FIRST: u16 = 10_000;

/// The first port of the kernel's ephemeral range (Linux's default when it cannot be read).
pub fn ephemeral_range_start() -> u16 {
    std::fs::read_to_string("/proc/sys/net/ipv4/ip_local_port_range")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .unwrap_or(32_768)
}

/// `n` distinct UDP ports on 127.0.0.1, free when returned, below the ephemeral range.
///
/// Each is bound while the rest are found (so none repeats) and released on return, for the
/// process that will bind it. Starts at a random point of the range so that concurrent callers
/// rarely try the same numbers.
pub fn free_udp_ports(n: usize) -> io::Result<Vec<u16>> {
    let end = ephemeral_range_start();
    if end <= FIRST || usize::from(end - FIRST) < n {
        return Err(io::Error::other(format!(
            "no room below the ephemeral range (starts at {end}) for {n} ports"
        )));
    }
    let span = u32::from(end - FIRST);
    let mut hasher = RandomState::new().build_hasher();
    hasher.write_u32(std::process::id());
    let start = (hasher.finish() % u64::from(span)) as u32;
    let mut held: Vec<UdpSocket> = Vec::with_capacity(n);
    for offset in 0..span {
        if held.len() == n {
            break;
        }
        let port = FIRST + ((start + offset) % span) as u16;
        if let Ok(socket) = UdpSocket::bind(("127.0.0.1", port)) {
            held.push(socket);
        }
    }
    if held.len() < n {
        return Err(io::Error::new(
            io::ErrorKind::AddrInUse,
            format!(
                "only {} of {n} free UDP ports on 127.0.0.1 in {FIRST}..{end}",
                held.len()
            ),
        ));
    }
    held.iter().map(|s| Ok(s.local_addr()?.port())).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ports_are_distinct_free_and_below_the_ephemeral_range() {
        let ports = free_udp_ports(8).unwrap();
        let mut unique = ports.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), 8, "{ports:?}");
        let end = ephemeral_range_start();
        assert!(ports.iter().all(|&p| (FIRST..end).contains(&p)), "{ports:?} vs {end}");
        // Released on return: the processes they are meant for can bind them.
        let bound: Vec<UdpSocket> = ports
            .iter()
            .map(|&p| UdpSocket::bind(("127.0.0.1", p)).unwrap())
            .collect();
        // And a port someone holds is never handed out.
        let again = free_udp_ports(8).unwrap();
        assert!(
            again.iter().all(|p| !ports.contains(p)),
            "{again:?} repeats a held port of {ports:?}"
        );
        drop(bound);
    }
}
