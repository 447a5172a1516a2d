//! A bad-tag flood at 100 000 datagrams/s on the daemon's four UDP input ports (issue 19):
//! three processes — the daemon (in-process simulator, 1 kHz deadline loop, teleop), the
//! attacker (`trocar-udp-attacker flood`: well-formed headers, random tags) and this test. The
//! daemon spends at most its per-tick HMAC budget on the flood, counts every frame it read,
//! and keeps teleoperating. Its missed deadlines are compared with a run in which the same
//! attacker floods four other ports at the same rate: the same competition for the two cores
//! (the attacker's sends, the kernel's work, a CPU hog if one runs), nothing for the daemon to
//! verify, so the difference is the daemon's own cost of the flood.

mod daemon_common;
use daemon_common::*;
use std::process::{Command, Stdio};
use std::time::Duration;

struct Run {
    metrics: serde_json::Value,
    sent: u64,
}

/// Where the attacker sends.
#[derive(Clone, Copy, PartialEq)]
enum Flood {
    /// The daemon's four input ports.
    Daemon,
    /// Four sockets of this test that nobody reads (the kernel drops what overflows).
    Decoy,
}

fn run(name: &str, flood: Flood) -> Run {
    let dir = temp_dir(name);
    // Every family with its own key, as between two PCs.
    let transport = keyed_udp_transport(&dir);
    let ports: toml::Table = toml::from_str(&transport).unwrap();
    let port = |m: &str| ports["udp"]["ports"][m].as_integer().unwrap();
    // The loop at SCHED_FIFO, as on the control PC (docs/operations.md), where permitted (the
    // daemon warns and runs normally where not): a CPU hog then cannot preempt the loop, and
    // what the flood costs is the daemon's own reading and verifying. Under a two-core hog
    // with normal scheduling the extra CPU time alone cost 67–87 deadlines against 2–9.
    let config = format!(
        "[robot]\nbackend = \"sim\"\nscenario = \"{}\"\n[trocar]\nsource = \"sim\"\n[start]\nmode = \"teleop\"\n\
         [rt]\nfifo_priority = 20\n[run]\ndir = \"{}\"\nduration_s = 4.0\n{}",
        scenario().display(),
        dir.join("run").display(),
        nested_transport(&transport)
    );
    std::fs::write(dir.join("daemon.toml"), config).unwrap();
    let decoys: Vec<std::net::UdpSocket> = (0..4)
        .map(|_| std::net::UdpSocket::bind("127.0.0.1:0").unwrap())
        .collect();
    let mut daemon = start_sim_daemon(&dir);
    let sent;
    {
        let mut a = Command::new(udp_attacker());
        a.args(["flood", "--rate-pps", "100000", "--seconds", "3"]);
        for (m, decoy) in ["trocar_estimate", "task_path", "master_state", "command"]
            .iter()
            .zip(&decoys)
        {
            let target = match flood {
                Flood::Daemon => port(m),
                Flood::Decoy => i64::from(decoy.local_addr().unwrap().port()),
            };
            a.args(["--target", &format!("{m}={target}")]);
        }
        let out = a.stderr(Stdio::inherit()).output().expect("run the attacker");
        assert!(out.status.success(), "attacker failed");
        let stdout = String::from_utf8_lossy(&out.stdout);
        sent = stdout
            .lines()
            .find_map(|l| l.strip_prefix("sent ")?.split_whitespace().next()?.parse().ok())
            .unwrap_or_else(|| panic!("no 'sent' line in {stdout:?}"));
    }
    wait_exit(&mut daemon, Duration::from_secs(40), "daemon");
    Run {
        metrics: read_json(&dir.join("run/metrics.json")),
        sent,
    }
}

#[test]
fn a_bad_tag_flood_at_100k_per_second_is_counted_within_the_hmac_budget_and_teleop_goes_on() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let quiet = run("flood-baseline", Flood::Decoy);
    let flooded = run("flood", Flood::Daemon);
    let m = &flooded.metrics;
    assert_eq!(m["final_mode"], "teleop", "events {}", m["events"]);
    assert!(flooded.sent > 200_000, "the attacker sent only {}", flooded.sent);
    // The baseline's flood went elsewhere: its daemon read none of it.
    assert!(quiet.sent > 200_000, "the decoy flood sent only {}", quiet.sent);
    let quiet_drops = quiet.metrics["transport_drops"].to_string();
    assert!(
        !quiet_drops.contains("bad_tag"),
        "the decoy flood reached the daemon: {quiet_drops}"
    );

    // Every frame the daemon read is counted, and no more were hashed than the budget allows.
    let drops = &m["transport_drops"];
    let sum = |reason: &str| -> u64 {
        ["trocar_estimate", "task_path", "master_state", "command"]
            .iter()
            .map(|p| drops[p][reason].as_u64().unwrap_or(0))
            .sum()
    };
    let (bad_tag, over_budget, overflow) = (sum("bad_tag"), sum("over_budget"), sum("socket_overflow"));
    let ticks = m["loop"]["ticks"].as_u64().unwrap();
    let budget = trocar_daemon::inputs::VERIFY_BUDGET_PER_TICK as u64;
    assert!(bad_tag > 0 && over_budget > 0, "drops {drops}");
    assert!(
        bad_tag <= budget * ticks,
        "{bad_tag} HMACs in {ticks} ticks: over the budget of {budget}"
    );
    // Every datagram is accounted for: read and hashed, read and over budget, or dropped by the
    // kernel from a full buffer (reported with the next datagram read, so the flood's last
    // moments, and what is still queued at exit, may be missing: at most 2 %).
    let counted = bad_tag + over_budget + overflow;
    assert!(
        counted <= flooded.sent && counted >= flooded.sent * 98 / 100,
        "counted {bad_tag} hashed + {over_budget} over budget + {overflow} kernel-dropped = {counted} of {} sent",
        flooded.sent
    );

    let missed = |r: &Run| r.metrics["loop"]["missed_deadlines"].as_u64().unwrap();
    let p99 = |r: &Run| r.metrics["loop"]["compute_us"]["p99_us"].as_f64().unwrap_or(f64::NAN);
    let fifo = |r: &Run| r.metrics["rt"]["fifo_priority"].as_i64();
    eprintln!(
        "loop SCHED_FIFO priority: flood {:?}, decoys {:?}",
        fifo(&flooded),
        fifo(&quiet)
    );
    eprintln!(
        "flood: {} sent, {bad_tag} hashed (bad_tag), {over_budget} over budget, {overflow} dropped by the kernel, \
         {ticks} ticks; missed deadlines {} \
         (flooding decoys instead {}); compute p99 {:.0} µs (decoys {:.0} µs)",
        flooded.sent,
        missed(&flooded),
        missed(&quiet),
        p99(&flooded),
        p99(&quiet)
    );
    // The baseline had the same attacker on the same cores (flooding decoys), so what is left
    // is the daemon's own cost of reading and verifying; the bound is 1 % of the ticks beyond it.
    // (Against a run without any attacker, a two-core CPU hog made this 84–274 vs 0–2.)
    assert!(
        missed(&flooded) <= missed(&quiet) + ticks / 100,
        "missed deadlines {} under the flood, {} with the flood on decoy ports",
        missed(&flooded),
        missed(&quiet)
    );
}
