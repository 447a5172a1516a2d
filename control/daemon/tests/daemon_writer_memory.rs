//! The writer's memory does not grow with the number of cycles (issue 19 item 5): the teleop
//! accumulator takes 10^6 cycles without allocating, and the whole writer thread (MCAP,
//! cycles.csv, the statistics) streams 10^5 cycle records with a peak heap and a retained
//! output that do not depend on their number. Its own test binary: the global allocator here
//! counts the live bytes of the whole process.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;
use trocar_daemon::blackbox::CycleRecord;
use trocar_daemon::log::{log_ring, LogRecord};
use trocar_daemon::stats::TeleopStats;
use trocar_daemon::writer::{Writer, WriterSetup};
use trocar_shared::{Mode, SafetyState};

struct Tracking;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);
thread_local! {
    /// Allocations made by this thread: the test harness's own threads (its progress timer on
    /// a loaded machine) must not count against the accumulator.
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn grew(bytes: usize) {
    let live = LIVE.fetch_add(bytes, Ordering::Relaxed) + bytes;
    PEAK.fetch_max(live, Ordering::Relaxed);
    let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
}

fn allocations_of_this_thread() -> usize {
    ALLOCATIONS.with(Cell::get)
}

unsafe impl GlobalAlloc for Tracking {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        grew(layout.size());
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
        grew(new_size);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Tracking = Tracking;

/// A teleop cycle `k` with errors that wander over the decades a run sees.
fn cycle(k: u64) -> CycleRecord {
    let x = (k as f64 * 0.618_033_988_75).fract();
    CycleRecord {
        time_s: k as f64 * 1e-3,
        mono_ns: 1_000_000_000 + k * 1_000_000,
        mode: Mode::Teleop.code(),
        safety: SafetyState::Ok.code(),
        tip_error_m: 1e-5 * 10f64.powf(3.0 * x),
        rcm_error_m: 1e-5 * 10f64.powf(2.0 * (1.0 - x)),
        path_deviation_m: 1e-4 * x,
        ..CycleRecord::default()
    }
}

#[test]
fn the_writers_memory_does_not_grow_with_the_number_of_cycles() {
    // The accumulator: 10^6 cycles, no allocation at all after construction.
    let mut stats = TeleopStats::default();
    let before = allocations_of_this_thread();
    // The counter sees this thread's allocations (else the assert below proves nothing).
    drop(std::hint::black_box(vec![0u8; 16]));
    assert_eq!(allocations_of_this_thread(), before + 1);
    let before = allocations_of_this_thread();
    for k in 0..1_000_000 {
        stats.push(&cycle(k));
    }
    assert_eq!(allocations_of_this_thread(), before, "the accumulator allocated");
    assert_eq!(stats.tip_error_m.count(), 1_000_000);
    drop(stats);

    // The writer thread's whole path, fed as fast as the ring takes it. The old writer kept
    // every cycle (456 bytes each): 10^5 of them would be 45 MB.
    let dir = std::env::temp_dir().join(format!("trocar-writer-memory-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let n = 100_000u64;
    let (mut tx, rx) = log_ring(4096);
    let writer = Writer::create(&dir, WriterSetup::mcap_only(true), tx.health.clone()).unwrap();
    let feeder = std::thread::spawn(move || {
        for k in 0..n {
            while tx.free() == 0 {
                std::thread::sleep(Duration::from_micros(200));
            }
            tx.push(LogRecord::Cycle(cycle(k)));
        }
    });
    let base = LIVE.load(Ordering::Relaxed);
    PEAK.store(base, Ordering::Relaxed);
    let out = writer.run(rx);
    feeder.join().unwrap();
    let peak = PEAK.load(Ordering::Relaxed) - base;
    let retained = LIVE.load(Ordering::Relaxed).saturating_sub(base);
    assert_eq!(out.cycles, n);
    assert_eq!(out.io.errors, 0, "{:?}", out.io);
    println!("writer, {n} cycles: heap peak +{peak} bytes, retained +{retained} bytes");
    // What it does hold: buffers, the current MCAP chunk's message index, one chunk index per
    // finished chunk, a few JSON values in flight.
    assert!(
        peak < 4 << 20,
        "the writer's heap peaked {peak} bytes above its start for {n} cycles"
    );
    assert!(
        retained < 1 << 20,
        "the writer's output holds {retained} bytes for {n} cycles"
    );
    let csv = std::fs::read_to_string(dir.join("cycles.csv")).unwrap();
    assert_eq!(csv.lines().count() as u64, n + 1);
    std::fs::remove_dir_all(&dir).ok();
}
