//! `trocar-udp-attacker`: the attacker of the UDP tests and benches, as its own process.
//!
//! Everything it sends goes to 127.0.0.1; it is a test tool, not a pentest kit.
//!
//! * `relay --to PORT` — a man in the middle: forwards every datagram arriving on its own
//!   port to `PORT` and keeps a copy. Prints `ready <port>`, then `captured <n>` after each
//!   frame. Commands on stdin: `replay` resends every captured frame to the target from another
//!   socket, one per `--replay-interval-us` (the stream's own pace; `replayed <n>`);
//!   `stop-forwarding` keeps capturing only.
//! * `forge --key-file F --message M --to PORT` — signs well-formed frames of `M` (valid
//!   payload, fresh wall-clock sequence) with the key in `F` used as if it were `M`'s family key
//!   (`--derive-as` another message: derived exactly as that message's key). What a holder of
//!   the vision key can do against the command port. Prints `sent <n>`.
//! * `flood --target M=PORT … --rate-pps N --seconds S` — well-formed headers with a tag of
//!   random bytes (every check but the HMAC passes), round-robin over the targets, paced in
//!   1 ms batches. Prints `ready`, then `sent <n> in <s> s`.
//! * `malformed --key-file F --message M --to PORT` — per round, four datagrams built from a
//!   frame of `M` sealed with the key in `F`: cut inside the header, longer than any frame, a
//!   header claiming one payload byte more than it carries, and a correctly sealed frame whose
//!   payload is a message that never went through a publisher (all-zero header inside: it
//!   fails validation after the tag). What a peer that holds the right key but sends garbage
//!   can do. Prints `sent <n>`.

use std::io::{BufRead, Write};
use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{bail, ensure, Context, Result};
use clap::{Parser, Subcommand};
use trocar_shared::clock::{monotonic_ns, realtime_us};
use trocar_shared::config::load_key_file;
use trocar_shared::frame::{FrameCodec, HEADER_LEN, MAX_FRAME_LEN, TAG_LEN};
use trocar_shared::messages::{encode, encoded_len};
use trocar_shared::sample::Example;
use trocar_shared::{with_message_type, Message, MessageKind};

#[derive(Parser)]
#[command(about = "UDP attacker for the trocar transport tests (loopback only)")]
struct Cli {
    #[command(subcommand)]
    mode: Mode,
}

#[derive(Subcommand)]
enum Mode {
    /// Forward to a port, capture everything, replay on request.
    Relay {
        /// Target port on 127.0.0.1.
        #[arg(long)]
        to: u16,
        /// Pause between replayed frames, µs.
        #[arg(long, default_value_t = 500)]
        replay_interval_us: u64,
    },
    /// Sign frames with a key that is not the message family's.
    Forge {
        /// The key the attacker holds (e.g. the vision key).
        #[arg(long)]
        key_file: PathBuf,
        /// Message to forge, e.g. command.
        #[arg(long)]
        message: String,
        /// Derive the per-message key as for this message instead (default: `--message`).
        #[arg(long)]
        derive_as: Option<String>,
        /// Target port on 127.0.0.1.
        #[arg(long)]
        to: u16,
        /// Frames to send.
        #[arg(long, default_value_t = 50)]
        count: u64,
        /// Pause between frames, µs.
        #[arg(long, default_value_t = 1000)]
        interval_us: u64,
    },
    /// Truncated, oversized, mis-sized and invalid-payload frames (module docs).
    Malformed {
        /// The key of the message's family (the frames pass or fail on their form, not the tag).
        #[arg(long)]
        key_file: PathBuf,
        /// Message to send, e.g. clock_probe.
        #[arg(long)]
        message: String,
        /// Target port on 127.0.0.1.
        #[arg(long)]
        to: u16,
        /// Rounds of the four datagrams.
        #[arg(long, default_value_t = 20)]
        count: u64,
        /// Pause between rounds, µs.
        #[arg(long, default_value_t = 1000)]
        interval_us: u64,
    },
    /// Valid-header, bad-tag frames at a fixed rate.
    Flood {
        /// `message=port`, repeatable.
        #[arg(long = "target", required = true)]
        targets: Vec<String>,
        /// Datagrams per second over all targets (1..=10_000_000).
        #[arg(long, default_value_t = 100_000)]
        rate_pps: u64,
        /// Duration, s (0 < s ≤ 3600).
        #[arg(long, default_value_t = 2.0)]
        seconds: f64,
    },
}

fn say(line: &str) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{line}");
    let _ = out.flush();
}

fn kind(name: &str) -> Result<MessageKind> {
    MessageKind::from_name(name).with_context(|| format!("unknown message {name:?}"))
}

fn main() -> Result<()> {
    match Cli::parse().mode {
        Mode::Relay { to, replay_interval_us } => relay(to, Duration::from_micros(replay_interval_us)),
        Mode::Forge {
            key_file,
            message,
            derive_as,
            to,
            count,
            interval_us,
        } => {
            let kind = kind(&message)?;
            let derive = derive_as.as_deref().map(self::kind).transpose()?.unwrap_or(kind);
            let key = load_key_file(&key_file, "--key-file")?;
            let codec = FrameCodec::for_message(&key, derive)?;
            with_message_type!(kind, T => forge::<T>(&codec, to, count, Duration::from_micros(interval_us)))
        }
        Mode::Malformed {
            key_file,
            message,
            to,
            count,
            interval_us,
        } => {
            let kind = kind(&message)?;
            let key = load_key_file(&key_file, "--key-file")?;
            let codec = FrameCodec::for_message(&key, kind)?;
            with_message_type!(kind, T => malformed::<T>(&codec, to, count, Duration::from_micros(interval_us)))
        }
        Mode::Flood {
            targets,
            rate_pps,
            seconds,
        } => {
            ensure!((1..=10_000_000).contains(&rate_pps), "--rate-pps: must be 1..=10000000");
            ensure!(
                seconds.is_finite() && seconds > 0.0 && seconds <= 3600.0,
                "--seconds: must be > 0 and <= 3600"
            );
            let mut parsed = Vec::new();
            for t in &targets {
                let Some((name, port)) = t.split_once('=') else {
                    bail!("--target {t:?}: expected message=port");
                };
                let port: u16 = port.parse().with_context(|| format!("--target {t:?}: port"))?;
                parsed.push((kind(name)?, SocketAddr::from(([127, 0, 0, 1], port))));
            }
            flood(&parsed, rate_pps, seconds)
        }
    }
}

fn relay(to: u16, replay_interval: Duration) -> Result<()> {
    let socket = UdpSocket::bind("127.0.0.1:0")?;
    socket.set_read_timeout(Some(Duration::from_millis(10)))?;
    let target = SocketAddr::from(([127, 0, 0, 1], to));
    let captured: Arc<Mutex<Vec<Vec<u8>>>> = Arc::default();
    let forwarding = Arc::new(AtomicBool::new(true));
    let count = Arc::new(AtomicUsize::new(0));
    say(&format!("ready {}", socket.local_addr()?.port()));
    {
        let (captured, forwarding) = (captured.clone(), forwarding.clone());
        std::thread::spawn(move || {
            for line in std::io::stdin().lock().lines() {
                let Ok(line) = line else { break };
                match line.trim() {
                    "replay" => {
                        let frames = captured.lock().unwrap().clone();
                        let out = UdpSocket::bind("127.0.0.1:0").expect("replay socket");
                        for f in &frames {
                            let _ = out.send_to(f, target);
                            std::thread::sleep(replay_interval);
                        }
                        say(&format!("replayed {}", frames.len()));
                    }
                    "stop-forwarding" => {
                        forwarding.store(false, Ordering::Relaxed);
                        say("forwarding off");
                    }
                    _ => {}
                }
            }
            std::process::exit(0);
        });
    }
    let mut buf = [0u8; 2048];
    let mut reported = 0;
    loop {
        if let Ok((n, _)) = socket.recv_from(&mut buf) {
            if forwarding.load(Ordering::Relaxed) {
                let _ = socket.send_to(&buf[..n], target);
            }
            captured.lock().unwrap().push(buf[..n].to_vec());
            count.fetch_add(1, Ordering::Relaxed);
        }
        let now = count.load(Ordering::Relaxed);
        if now != reported {
            reported = now;
            say(&format!("captured {now}"));
        }
    }
}

fn malformed<T: Example>(codec: &FrameCodec, to: u16, count: u64, interval: Duration) -> Result<()> {
    let socket = UdpSocket::bind("127.0.0.1:0")?;
    let target = SocketAddr::from(([127, 0, 0, 1], to));
    let mut buf = [0u8; MAX_FRAME_LEN + 64];
    let mut last_seq = 0;
    let mut sent = 0u64;
    let mut seal = |msg: &T, buf: &mut [u8]| -> Result<usize> {
        let n = encode(msg, &mut buf[HEADER_LEN..])?;
        let seq = realtime_us().max(last_seq + 1);
        last_seq = seq;
        Ok(codec.seal(T::KIND, seq, monotonic_ns(), n, buf))
    };
    for i in 1..=count {
        let valid = T::example(1_000 + i).stamped(i, monotonic_ns());
        let len = seal(&valid, &mut buf)?;
        // Cut inside the header.
        socket.send_to(&buf[..HEADER_LEN / 2], target)?;
        // Longer than any frame: the sealed frame and junk after it.
        socket.send_to(&buf[..], target)?;
        // The header claims one payload byte more than the datagram carries.
        let claimed = u32::from_le_bytes(buf[24..28].try_into()?) + 1;
        buf[24..28].copy_from_slice(&claimed.to_le_bytes());
        socket.send_to(&buf[..len], target)?;
        // Sealed with the right key, a payload that never went through a publisher.
        let len = seal(&T::example(1_000 + i), &mut buf)?;
        socket.send_to(&buf[..len], target)?;
        sent += 4;
        std::thread::sleep(interval);
    }
    say(&format!("sent {sent}"));
    Ok(())
}

fn forge<T: Example>(codec: &FrameCodec, to: u16, count: u64, interval: Duration) -> Result<()> {
    let socket = UdpSocket::bind("127.0.0.1:0")?;
    let target = SocketAddr::from(([127, 0, 0, 1], to));
    let mut buf = [0u8; MAX_FRAME_LEN];
    let mut last_seq = 0;
    for i in 1..=count {
        let msg = T::example(1_000 + i).stamped(i, monotonic_ns());
        let n = encode(&msg, &mut buf[HEADER_LEN..])?;
        let seq = realtime_us().max(last_seq + 1);
        last_seq = seq;
        let len = codec.seal(T::KIND, seq, msg.header().stamp_ns, n, &mut buf);
        socket.send_to(&buf[..len], target)?;
        std::thread::sleep(interval);
    }
    say(&format!("sent {count}"));
    Ok(())
}

/// A frame of `kind` whose every field is right except the tag (random bytes), with a fresh
/// wall-clock sequence each time the caller rewrites bytes 8..16.
fn bad_tag_frame(kind: MessageKind) -> Vec<u8> {
    with_message_type!(kind, T => {
        let codec = FrameCodec::with_key(&[0x42; 32]).expect("32-byte key");
        let msg = T::example(1).stamped(1, monotonic_ns());
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = encode(&msg, &mut buf[HEADER_LEN..]).expect("fits");
        debug_assert_eq!(n, encoded_len::<T>());
        let len = codec.seal(T::KIND, realtime_us(), msg.header().stamp_ns, n, &mut buf);
        let mut frame = buf[..len].to_vec();
        // Not the key the subscriber has: scramble the tag so it never verifies.
        for (i, b) in frame[len - TAG_LEN..].iter_mut().enumerate() {
            *b ^= 0x5a ^ i as u8;
        }
        frame
    })
}

fn flood(targets: &[(MessageKind, SocketAddr)], rate_pps: u64, seconds: f64) -> Result<()> {
    let socket = UdpSocket::bind("127.0.0.1:0")?;
    socket.set_nonblocking(true)?;
    let mut frames: Vec<(Vec<u8>, SocketAddr)> = targets.iter().map(|(k, a)| (bad_tag_frame(*k), *a)).collect();
    say("ready");
    let start = Instant::now();
    let end = start + Duration::from_secs_f64(seconds);
    let per_ms = rate_pps.div_ceil(1000);
    let mut sent: u64 = 0;
    let mut batch = 0u32;
    while Instant::now() < end {
        batch += 1;
        let seq = realtime_us().to_le_bytes();
        for i in 0..per_ms {
            let (frame, addr) = &mut frames[(i as usize) % targets.len()];
            frame[8..16].copy_from_slice(&seq);
            // A full socket buffer is the point of a flood: ignore WouldBlock.
            if socket.send_to(frame, *addr).is_ok() {
                sent += 1;
            }
        }
        let deadline = start + Duration::from_millis(batch as u64);
        if let Some(wait) = deadline.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
    say(&format!("sent {sent} in {:.2} s", start.elapsed().as_secs_f64()));
    Ok(())
}
