//! A black-box dump after a dead link reaches disk (issue 19 item 5): the daemon and
//! `sim-robot` as separate processes over real FRI on 127.0.0.1; the robot process is SIGKILLed
//! in teleop (a cut cable), the daemon raises `communication_timeout` and dumps its black box
//! while the robot stays silent, and SIGINT afterwards still leaves the whole dump.

mod daemon_common;
use daemon_common::*;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

#[path = "../../test-support/poll.rs"]
mod poll;
use poll::poll;

fn lines(path: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

fn blackboxes(run: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(run)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap().to_string_lossy().starts_with("blackbox-"))
        .collect();
    files.sort();
    files
}

/// What a dead-link run left: the communication-timeout event and the black box read at the
/// moment SIGINT was sent (records) and after the daemon exited.
struct DeadLink {
    event: serde_json::Value,
    records_at_sigint: usize,
    blackbox: Vec<serde_json::Value>,
}

/// Daemon in teleop against sim-robot; once `teleop_rows` logged teleop cycles are on disk the
/// robot is SIGKILLed; after the daemon's `communication_timeout` event, `before_sigint` runs,
/// then SIGINT.
fn dead_link(name: &str, robot_extra: &str, blackbox_cycles: usize, before_sigint: impl FnOnce(&Path)) -> DeadLink {
    let dir = temp_dir(name);
    let prefix = prefix(name);
    let extra = format!("[safety]\nblackbox_cycles = {blackbox_cycles}");
    let mut daemon = start_daemon(&dir, &prefix, 120.0, robot_extra, &extra);
    let mut robot = start_robot(&dir, daemon.port, &prefix, 120.0, &["--publish-trocar-hz", "100"]);
    // A full black box of teleop cycles (log_every = 5: each row is 5 cycles).
    let teleop_rows = blackbox_cycles / 5 + 20;
    poll(Duration::from_secs(60), "teleop cycles in cycles.csv", || {
        let csv = std::fs::read_to_string(daemon.dir.join("cycles.csv")).ok()?;
        (csv.lines().filter(|l| l.contains(",teleop,ok,")).count() >= teleop_rows).then_some(())
    });
    robot.kill().unwrap(); // SIGKILL: the link goes silent
    robot.wait().unwrap();
    let event = poll(Duration::from_secs(10), "communication_timeout in events.jsonl", || {
        lines(&daemon.dir.join("events.jsonl"))
            .into_iter()
            .find(|e| e["reason"] == "communication_timeout")
    });
    assert_eq!(event["reaction"], "safe_stop");
    assert_eq!(event["mode"], "safe_stop");
    before_sigint(&daemon.dir);
    let records_at_sigint = blackboxes(&daemon.dir).first().map_or(0, |f| lines(f).len());
    // SAFETY: kill(2) on our own child.
    unsafe {
        libc::kill(daemon.child.id() as i32, libc::SIGINT);
    }
    wait_exit(&mut daemon.child, Duration::from_secs(30), "daemon");
    let files = blackboxes(&daemon.dir);
    assert_eq!(files.len(), 1, "one stop, one dump: {files:?}");
    let metrics = read_json(&daemon.dir.join("metrics.json"));
    assert_eq!(metrics["blackbox_dumps"], 1);
    assert_eq!(metrics["final_mode"], "safe_stop");
    DeadLink {
        event,
        records_at_sigint,
        blackbox: lines(&files[0]),
    }
}

impl DeadLink {
    /// `n` consecutive cycles, the last one the last measurement before the silence (the
    /// event's time is the tick's, which a silence does not advance).
    fn assert_dump_of_the_last(&self, n: usize) {
        let b = &self.blackbox;
        assert_eq!(b.len(), n, "the dump holds {} of {n} records", b.len());
        let last = b.last().unwrap();
        assert_eq!(
            last["time_s"], self.event["time_s"],
            "last record {last} vs event {}",
            self.event
        );
        assert_eq!(last["mode"], trocar_shared::Mode::Teleop.code(), "{last}");
        let t: Vec<f64> = b.iter().map(|r| r["time_s"].as_f64().unwrap()).collect();
        assert!(
            t.windows(2).all(|w| w[1] > w[0] && w[1] - w[0] < 0.05),
            "not consecutive cycles"
        );
    }
}

#[test]
fn a_dump_after_a_dead_link_reaches_disk_while_the_robot_stays_silent() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let out = dead_link("bbsilent", "", 500, |run| {
        // The robot never comes back: the dump is drained on silent cycles and flushed per
        // batch, so it is complete on disk while the daemon still runs.
        let start = Instant::now();
        poll(Duration::from_secs(10), "500 records in blackbox-1.jsonl", || {
            (lines(&run.join("blackbox-1.jsonl")).len() == 500).then_some(())
        });
        println!("dump complete on disk {:?} after the event was seen", start.elapsed());
    });
    out.assert_dump_of_the_last(500);
}

#[test]
fn a_dump_still_draining_when_the_daemon_is_stopped_is_written_whole() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    // Silent cycles every 50 ms drain 16 records each (≈ 3 s for 1000): SIGINT comes long
    // before, and the end of the run hands the rest to the writer.
    let out = dead_link("bbsigint", "recv_timeout_ms = 50.0", 1000, |_| {});
    println!("{} of 1000 records on disk at SIGINT", out.records_at_sigint);
    assert!(
        out.records_at_sigint < 1000,
        "the dump was complete before SIGINT ({} records): nothing left for the end of the run",
        out.records_at_sigint
    );
    out.assert_dump_of_the_last(1000);
}
