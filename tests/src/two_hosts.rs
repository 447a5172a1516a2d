//! Two machines on one (the Breathing issue's test of one clock across PCs): the vision process
//! gets a network namespace of its own, joined to ours by a veth pair, and a time namespace of
//! its own whose `CLOCK_MONOTONIC` runs a fixed offset ahead of ours. Needs root (or
//! CAP_SYS_ADMIN + CAP_NET_ADMIN), `ip` (iproute2) and Linux ≥ 5.11 (exec enters the time
//! namespace set up by the parent).

use anyhow::{bail, Context, Result};
use std::ffi::CString;
use std::net::IpAddr;
use std::process::Command;

/// Where the vision "host" is: what the run folder and the vision process need.
#[derive(Clone, Debug, serde::Serialize)]
pub struct VisionHost {
    /// The network namespace (`ip netns` name, `/run/netns/<name>`).
    pub netns: String,
    /// Vision's address (inside the namespace) and the daemon's (our end of the veth pair).
    pub vision_ip: IpAddr,
    pub control_ip: IpAddr,
    /// Vision's `CLOCK_MONOTONIC` − ours (ns), exact: the time namespace's offset.
    pub monotonic_offset_ns: i64,
}

/// The namespace and veth pair, removed on drop.
pub struct TwoHosts {
    pub host: VisionHost,
}

fn ip(args: &[&str]) -> Result<()> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .context("run `ip` (iproute2): install it (`apt-get install iproute2`)")?;
    if !out.status.success() {
        bail!(
            "`ip {}` failed: {} (two hosts on one need root: network namespaces and a veth pair)",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    Ok(())
}

impl TwoHosts {
    /// A namespace `trocar-<pid>` with vision at 10.211.N.2 and us at 10.211.N.1 (/30), its
    /// clock `monotonic_offset_ns` ahead (negative: behind).
    pub fn create(monotonic_offset_ns: i64) -> Result<Self> {
        let pid = std::process::id();
        let netns = format!("trocar-{pid}");
        let n = pid % 250 + 1;
        let (ours, theirs) = (format!("trv{pid}a"), format!("trv{pid}b"));
        let host = VisionHost {
            netns: netns.clone(),
            vision_ip: format!("10.211.{n}.2").parse()?,
            control_ip: format!("10.211.{n}.1").parse()?,
            monotonic_offset_ns,
        };
        let hosts = TwoHosts { host };
        // A namespace left by a killed earlier run of this pid is replaced.
        let _ = ip(&["netns", "del", &netns]);
        ip(&["netns", "add", &netns])?;
        ip(&[
            "link", "add", &ours, "type", "veth", "peer", "name", &theirs, "netns", &netns,
        ])?;
        ip(&["addr", "add", &format!("10.211.{n}.1/30"), "dev", &ours])?;
        ip(&["link", "set", &ours, "up"])?;
        ip(&["-n", &netns, "addr", "add", &format!("10.211.{n}.2/30"), "dev", &theirs])?;
        ip(&["-n", &netns, "link", "set", &theirs, "up"])?;
        ip(&["-n", &netns, "link", "set", "lo", "up"])?;
        Ok(hosts)
    }
}

impl Drop for TwoHosts {
    fn drop(&mut self) {
        // Deleting the namespace deletes its end of the pair, and with it ours.
        let _ = ip(&["netns", "del", &self.host.netns]);
    }
}

/// What a child needs to enter the vision host between fork and exec: prepared before the fork
/// (no allocation after it).
pub struct Entry {
    netns: std::fs::File,
    offsets_path: CString,
    offsets: Vec<u8>,
}

impl Entry {
    pub fn new(host: &VisionHost) -> Result<Self> {
        let path = format!("/run/netns/{}", host.netns);
        Ok(Entry {
            netns: std::fs::File::open(&path).with_context(|| format!("open {path}"))?,
            offsets_path: CString::new("/proc/self/timens_offsets")?,
            // "<clock> <seconds> <nanoseconds>", nanoseconds in 0..1e9 (seconds may be negative).
            offsets: format!(
                "monotonic {} {}\n",
                host.monotonic_offset_ns.div_euclid(1_000_000_000),
                host.monotonic_offset_ns.rem_euclid(1_000_000_000)
            )
            .into_bytes(),
        })
    }

    /// In the forked child: join the network namespace, create a time namespace with the
    /// offset; the exec that follows enters it. Only system calls (async-signal-safe).
    pub fn enter(&self) -> std::io::Result<()> {
        use std::os::fd::AsRawFd;
        let err = std::io::Error::last_os_error;
        // SAFETY: plain system calls on a valid fd, a NUL-terminated path and a live buffer.
        unsafe {
            if libc::setns(self.netns.as_raw_fd(), libc::CLONE_NEWNET) != 0 {
                return Err(err());
            }
            if libc::unshare(libc::CLONE_NEWTIME) != 0 {
                return Err(err());
            }
            let fd = libc::open(self.offsets_path.as_ptr(), libc::O_WRONLY);
            if fd < 0 {
                return Err(err());
            }
            let n = libc::write(fd, self.offsets.as_ptr().cast(), self.offsets.len());
            libc::close(fd);
            if n != self.offsets.len() as isize {
                return Err(err());
            }
        }
        Ok(())
    }
}
