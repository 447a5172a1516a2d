//! Daemon loop benchmark: the real loop body (`Tick`, `ihrcc` in teleop, supervisor, torque
//! shaping, log push) on the in-process simulator, paced at 1 kHz by absolute-deadline sleeps
//! (`clock_nanosleep(TIMER_ABSTIME)`) for `--seconds` (default 10). Reports the compute time of
//! the tick body (p50/p99/max) and the wake-up jitter; the plant step (`World::advance`) is
//! timed separately because on the real robot it happens in the KRC, not here.
//!
//! `cargo bench -p trocar-daemon --bench daemon_loop -- --seconds 10`

use std::path::Path;
use trocar_daemon::log::log_ring;
use trocar_daemon::stats::Histogram;
use trocar_daemon::{DaemonConfig, Robot, SimRobot, Tick, TickInput, Wait};
use trocar_shared::clock::monotonic_ns;
use trocar_sim::{Scenario, World};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let seconds: f64 = args
        .iter()
        .position(|a| a == "--seconds")
        .and_then(|i| args.get(i + 1))
        .and_then(|s| s.parse().ok())
        .unwrap_or(10.0);
    let scenario =
        Scenario::from_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/001_teleop.toml")).unwrap();
    let config = DaemonConfig::in_process_teleop();
    let (producer, mut consumer) = log_ring(1 << 16);
    let drain = std::thread::spawn(move || loop {
        while consumer.pop().is_ok() {}
        if consumer.is_abandoned() {
            return;
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    });
    let mut robot = SimRobot::new(World::new(&scenario).unwrap(), true);
    let mut tick = Tick::new(&config, &scenario, producer, robot.period_s()).unwrap();
    let mut plant = Histogram::default();
    let cycles = (seconds * 1000.0) as u64;
    for _ in 0..cycles {
        let Wait::Sample(sample) = robot.wait_state().unwrap() else {
            unreachable!()
        };
        let t0 = monotonic_ns();
        let tau = tick.step(&TickInput::sample(t0, sample)).torque.unwrap();
        let t1 = monotonic_ns();
        robot.write_torque(&tau).unwrap();
        plant.record(monotonic_ns() - t1);
        tick.stats
            .record(t1 - t0, sample.wakeup_late_ns, t1 > sample.deadline_ns);
    }
    let c = tick.stats.compute.summary();
    let w = tick.stats.wakeup.summary();
    let p = plant.summary();
    println!("daemon loop, ihrcc teleop on the in-process simulator, {cycles} cycles at 1 kHz");
    println!(
        "tick compute  µs: p50 {:.1}  p99 {:.1}  p99.9 {:.1}  max {:.1}  mean {:.1}",
        c.p50_us, c.p99_us, c.p999_us, c.max_us, c.mean_us
    );
    println!(
        "wake-up late  µs: p50 {:.1}  p99 {:.1}  p99.9 {:.1}  max {:.1}",
        w.p50_us, w.p99_us, w.p999_us, w.max_us
    );
    println!(
        "plant step    µs: p50 {:.1}  p99 {:.1}  max {:.1} (simulator only; the KRC on hardware)",
        p.p50_us, p.p99_us, p.max_us
    );
    println!(
        "missed deadlines: {} of {}; final mode {:?}",
        tick.stats.missed_deadlines, tick.stats.ticks, tick.mode
    );
    drop(tick);
    drain.join().unwrap();
}
